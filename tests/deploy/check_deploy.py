#!/usr/bin/env python3
"""Checks deploy/ as far as this machine allows: every YAML file parses, the
Kubernetes objects and the compose file refer to each other consistently,
the systemd units pass `systemd-analyze verify` (with ExecStart pointed at
the built programs) where that tool exists, and the Slurm script parses.

usage: check_deploy.py SOURCE_DIR COORDINATOR_BIN WORKER_BIN"""
import glob
import os
import shutil
import subprocess
import sys
import tempfile

import yaml

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def main():
    src, coord_bin, worker_bin = sys.argv[1:4]
    deploy = os.path.join(src, "deploy")

    docs = {}
    for path in sorted(glob.glob(os.path.join(deploy, "**", "*.yaml"), recursive=True)):
        try:
            docs[path] = [d for d in yaml.safe_load_all(open(path)) if d is not None]
            check(True, "%s parses" % os.path.relpath(path, src))
        except yaml.YAMLError as e:
            check(False, "%s parses: %s" % (os.path.relpath(path, src), e))

    k8s = [d for p, ds in docs.items() if "/kubernetes/" in p for d in ds]
    by_kind = {}
    for d in k8s:
        by_kind.setdefault(d.get("kind"), []).append(d)
    for kind in ("Service", "StatefulSet", "Deployment", "Secret"):
        check(kind in by_kind, "kubernetes has a %s" % kind)
    if not failures:
        svc, sts = by_kind["Service"][0], by_kind["StatefulSet"][0]
        dep, secret = by_kind["Deployment"][0], by_kind["Secret"][0]
        labels = sts["spec"]["template"]["metadata"]["labels"]
        check(svc["spec"]["selector"].items() <= labels.items(),
              "the Service selects the coordinator's pods")
        check(sts["spec"]["serviceName"] == svc["metadata"]["name"],
              "the StatefulSet names its Service")
        check(bool(sts["spec"].get("volumeClaimTemplates")),
              "the coordinator's data folder is on a volume claim")
        mounts = {m["name"]: m["mountPath"]
                  for m in sts["spec"]["template"]["spec"]["containers"][0]["volumeMounts"]}
        args = sts["spec"]["template"]["spec"]["containers"][0]["args"]
        data_dir = args[args.index("--data-dir") + 1]
        check(data_dir.startswith(mounts.get("data", "?")),
              "--data-dir lies on the claimed volume")
        wargs = dep["spec"]["template"]["spec"]["containers"][0]["args"]
        target = wargs[wargs.index("--coordinator") + 1]
        port = svc["spec"]["ports"][0]["port"]
        check(target == "%s:%d" % (svc["metadata"]["name"], port),
              "workers point at the coordinator's Service")
        keys = set(secret.get("stringData", {})) | set(secret.get("data", {}))
        for pod in (sts, dep):
            for v in pod["spec"]["template"]["spec"].get("volumes", []):
                if "secret" in v:
                    check(v["secret"]["secretName"] == secret["metadata"]["name"],
                          "%s mounts the token Secret" % pod["kind"])
                    for item in v["secret"].get("items", []):
                        check(item["key"] in keys, "Secret key %s exists" % item["key"])

    compose = docs.get(os.path.join(deploy, "compose.yaml"), [{}])[0]
    services = compose.get("services", {})
    check({"coordinator", "worker"} <= set(services), "compose has a coordinator and workers")
    if "worker" in services:
        cmd = services["worker"]["command"]
        check(cmd[cmd.index("--coordinator") + 1] == "coordinator:7878",
              "compose workers point at the coordinator service")
        for s in services.values():
            for name in s.get("secrets", []):
                check(name in compose.get("secrets", {}), "compose secret %s is declared" % name)

    cf = open(os.path.join(deploy, "container", "Containerfile")).read()
    check(cf.count("FROM debian:12") == 2 and "COPY --from=build" in cf,
          "the Containerfile is a two-stage Debian 12 build")

    r = subprocess.run(["bash", "-n", os.path.join(deploy, "slurm", "metrofarm-workers.sbatch")])
    check(r.returncode == 0, "the Slurm batch script parses")

    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        print("skip systemd-analyze verify: not installed")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            units = []
            for unit in glob.glob(os.path.join(deploy, "systemd", "*.service")):
                text = open(unit).read()
                text = text.replace("/usr/local/bin/metrofarm-coordinator", coord_bin)
                text = text.replace("/usr/local/bin/metrofarm-worker", worker_bin)
                name = os.path.basename(unit).replace("@.service", "@localhost:7878.service")
                out = os.path.join(tmp, name)
                open(out, "w").write(text)
                units.append(out)
            r = subprocess.run([analyze, "verify"] + units, capture_output=True, text=True)
            # Without a running systemd (containers), verify can only complain
            # about the manager; those lines are not about the units.
            problems = [l for l in (r.stdout + r.stderr).splitlines()
                        if l.strip() and "metrofarm" in l]
            for l in problems:
                print("     " + l)
            check(not problems, "systemd-analyze verify reports nothing about the units")

    if failures:
        print("%d check(s) failed" % len(failures))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
