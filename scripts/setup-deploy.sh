#!/usr/bin/env bash
# Installs the Debian packages the deploy tests need (when missing): Slurm's
# controller, node daemon and client commands with munge for the live Slurm
# test, systemd for systemd-analyze, man-db and groff for the man pages.
# The tests start daemons of their own. Debian enables the packages' units:
# munge.service then runs with the key its postinst made, while slurmctld
# and slurmd stay down without /etc/slurm/slurm.conf; the tests use neither.
#   scripts/setup-deploy.sh
set -euo pipefail

packages=(slurmctld slurmd slurm-client munge systemd man-db groff-base bash-completion
  dpkg-dev file util-linux iproute2)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "setup-deploy: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "setup-deploy: run as root to install packages" >&2; exit 1; }
  sudo=sudo
fi
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
