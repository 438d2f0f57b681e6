#!/usr/bin/env bash
# Builds the Debian package from the build tree (cpack -G DEB), installs it
# with dpkg -i, runs the installed programs, verifies the installed units
# and that nothing enabled them, then removes the package and checks that
# every file it brought is gone. The package is removed again on any exit.
# Exit 77 (skipped): not root, no dpkg, or a metrofarm package already
# installed (it is not ours to replace).
#   test_package.sh SOURCE_DIR BUILD_DIR
set -uo pipefail
src="$(cd "$1" && pwd)"
build="$(cd "$2" && pwd)"
fail=0
ok() { echo "ok   $*"; }
bad() { echo "FAIL $*"; fail=1; }
expect() { local what="$1"; shift; if "$@"; then ok "$what"; else bad "$what"; fi; }

[ "$(id -u)" -eq 0 ] || { echo "skip: dpkg -i needs root"; exit 77; }
command -v dpkg >/dev/null && command -v cpack >/dev/null ||
  { echo "skip: dpkg or cpack is missing"; exit 77; }
if dpkg-query -W -f='${Status}' metrofarm 2>/dev/null | grep -q "ok installed"; then
  echo "skip: a metrofarm package is installed already; not replacing it"
  exit 77
fi

out="$build/package"
rm -f "$out"/metrofarm_*.deb
(cd "$build" && cpack -G DEB >"$build/cpack.log" 2>&1) || { cat "$build/cpack.log"; bad "cpack -G DEB"; exit 1; }
deb=$(ls "$out"/metrofarm_*.deb)
ok "cpack made $(basename "$deb")"

listing=$(dpkg-deb -c "$deb" | awk '{print $6}' | sed 's|^\./|/|')
for f in /usr/bin/metrofarm /usr/bin/metrofarm-coordinator /usr/bin/metrofarm-worker \
  /usr/lib/systemd/system/metrofarm-coordinator.service \
  /usr/lib/systemd/system/metrofarm-worker@.service \
  /usr/share/man/man1/metrofarm.1.gz /usr/share/man/man8/metrofarm-coordinator.8.gz \
  /usr/share/man/man8/metrofarm-worker.8.gz /usr/share/bash-completion/completions/metrofarm \
  /usr/share/doc/metrofarm/deploy/slurm/metrofarm-workers.sbatch \
  /usr/share/doc/metrofarm/deploy/kubernetes/worker.yaml \
  /usr/share/doc/metrofarm/examples/metrofarm-coordinator.conf; do
  expect "the package holds $f" grep -qx "$f" <<<"$listing"
done
expect "the package depends on libembree3-3" grep -q libembree3-3 <<<"$(dpkg-deb -f "$deb" Depends)"

installed=0
cleanup() {
  if [ $installed -eq 1 ]; then
    dpkg --purge metrofarm >/dev/null 2>&1 || echo "cleanup: dpkg --purge metrofarm failed"
  fi
}
trap cleanup EXIT

if ! dpkg -i "$deb" >"$build/dpkg-install.log" 2>&1; then
  cat "$build/dpkg-install.log"
  installed=1
  bad "dpkg -i"
  exit 1
fi
installed=1
ok "dpkg -i $(basename "$deb")"

want="$("$build/cli/metrofarm" --version)"
expect "/usr/bin/metrofarm --version says '$want'" test "$(/usr/bin/metrofarm --version)" = "$want"
expect "metrofarm-coordinator --help" eval '/usr/bin/metrofarm-coordinator --help | grep -q -- --listen'
expect "metrofarm-worker --version" eval '/usr/bin/metrofarm-worker --version | grep -q "(protocol "'
expect "the installed programs find their libraries" eval \
  '! ldd /usr/bin/metrofarm /usr/bin/metrofarm-coordinator /usr/bin/metrofarm-worker | grep -q "not found"'
# Minimal images tell dpkg to leave man pages out (path-exclude).
if grep -qs '^path-exclude=*/usr/share/man' /etc/dpkg/dpkg.cfg.d/*; then
  echo "skip man: dpkg excludes /usr/share/man on this machine"
else
  expect "man finds metrofarm(1)" test "$(man -w metrofarm)" = /usr/share/man/man1/metrofarm.1.gz
  expect "man renders metrofarm-worker(8)" eval 'MANWIDTH=80 man metrofarm-worker 2>/dev/null | grep -q "SIGTERM"'
fi

units=/usr/lib/systemd/system
for u in metrofarm-coordinator.service metrofarm-worker@.service; do
  expect "$u starts /usr/bin" grep -q '^ExecStart=/usr/bin/metrofarm-' "$units/$u"
  # Apart from the programs' folder, the unit is deploy/systemd's, line
  # for line: every hardening option it has.
  expect "$u is deploy/systemd/$u with /usr/bin" \
    diff <(sed 's|/usr/local/bin/|/usr/bin/|' "$src/deploy/systemd/$u") "$units/$u"
  expect "$u sandboxes (ProtectSystem=strict, DynamicUser=yes)" \
    eval "grep -qx ProtectSystem=strict '$units/$u' && grep -qx DynamicUser=yes '$units/$u'"
done
if command -v systemd-analyze >/dev/null; then
  # An instance of the template is verified through a copy named for it.
  tmp=$(mktemp -d)
  cp "$units/metrofarm-worker@.service" "$tmp/metrofarm-worker@127.0.0.1:7878.service"
  v=$(systemd-analyze verify "$units/metrofarm-coordinator.service" \
    "$tmp/metrofarm-worker@127.0.0.1:7878.service" 2>&1 | grep metrofarm)
  rm -rf "$tmp"
  [ -n "$v" ] && echo "$v"
  expect "systemd-analyze verify reports nothing about the installed units" test -z "$v"
else
  echo "skip systemd-analyze verify: not installed"
fi
enabled=$(find /etc/systemd/system -name 'metrofarm*' 2>/dev/null)
expect "no unit was enabled (nothing under /etc/systemd/system)" test -z "$enabled"
expect "systemctl calls the coordinator unit disabled" \
  test "$(systemctl is-enabled metrofarm-coordinator.service 2>/dev/null)" = disabled

files=$(dpkg -L metrofarm | while read -r f; do [ -f "$f" ] && echo "$f"; done)
if dpkg --purge metrofarm >"$build/dpkg-remove.log" 2>&1; then
  installed=0
  ok "dpkg --purge metrofarm"
else
  cat "$build/dpkg-remove.log"
  bad "dpkg --purge metrofarm"
fi
left=$(for f in $files; do [ -e "$f" ] && echo "$f"; done)
expect "the removal left none of the package's $(wc -l <<<"$files") files" test -z "$left"
expect "dpkg no longer lists metrofarm" eval \
  '! dpkg-query -W -f="\${Status}" metrofarm 2>/dev/null | grep -q "ok installed"'
[ $fail -eq 0 ] && echo "package: all checks passed"
exit $fail
