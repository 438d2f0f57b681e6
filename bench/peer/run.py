#!/usr/bin/env python3
"""metrofarm against the peer renderer (Tungsten 0.2.2) at equal wall time on
Bitterli's Cornell box, 256x256, max depth 64, box pixel filter, 2 threads:
PT, BDPT, PSSMLT over BDPT and MMLT, each given the same seconds.

  bench/peer/run.py [--peer TUNGSTEN] [--seconds 30] [--reference REF]
                    [--algorithms pt,bdpt,pssmlt,mmlt] [--out FILE.md]

The peer's scene files are in ../shared/peer (its README says how they were
made and how the peer is run; the figures in the speed issue came from
there). With --peer the peer's binary is run on them the same way, one run
at a time, alternating with metrofarm's; without it, metrofarm's half is
printed beside the peer's figures measured earlier on this machine class.

Error: relMSE with epsilon 0.01 against REF (by default the published
reference of the scene, 1024x1024, box-filtered to 256x256 by `metrofarm
compare`), per colour channel as the issue quotes it and in luminance,
emitters masked (--mask-above 5, a 3-pixel ring). PT and BDPT have no time
budget: their samples per pixel are sized from calibration runs of 2 and 10 spp, and
the wall time they took is printed. MCMC rows give the report's chain-phase
mutations per second (the pool and the separate pass excluded), and MMLT
runs through the embedded farm, as `render` does by default."""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CLI = os.environ.get("METROFARM_CLI", os.path.join(ROOT, "build", "cli", "metrofarm"))
SHARED = os.path.join(ROOT, "..", "shared")
SCENE = os.path.join(SHARED, "scenes", "cornell-box", "scene-v4.pbrt")
PUBLISHED = os.path.join(SHARED, "scenes", "cornell-box", "TungstenRender.exr")
PEER_SCENES = os.path.join(SHARED, "peer")
SIZE = ["--resolution", "256x256", "--max-depth", "64", "--threads", "2"]

# The peer's side as the speed issue measured it (30 s each, 2 threads, this
# machine class): samples (or mutations) per pixel, and relMSE per channel.
PEER_FIGURES = {
    "pt": ("320 spp", 2.50e-4),
    "bdpt": ("52 spp", 9.73e-4),
    "pssmlt": ("48 mutations/pixel", 8.36e-3),
    "mmlt": ("1,248 mutations/pixel (2.73 M/s)", 9.88e-4),
}
PEER_FILES = {"pt": "scene_pt.json", "bdpt": "scene_bdpt.json", "pssmlt": "scene_pssmlt.json",
              "mmlt": "scene_mmlt.json"}


def metrofarm(args):
    t0 = time.monotonic()
    r = subprocess.run([CLI] + args, capture_output=True, text=True)
    dt = time.monotonic() - t0
    if r.returncode != 0:
        sys.exit("metrofarm %s failed (%d):\n%s" % (" ".join(args), r.returncode, r.stderr))
    return dt


def compare(image, reference):
    r = subprocess.run([CLI, "compare", image, reference, "--mask-above", "5"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit("metrofarm compare %s %s failed:\n%s" % (image, reference, r.stderr))
    return json.loads(r.stdout)


def ours(algo, seconds, tmp, reference):
    out = os.path.join(tmp, "mf-%s.exr" % algo)
    if algo in ("pt", "bdpt"):
        # Two calibration runs: their difference is the time of 8 spp
        # without the start-up (scene load, BVH build, EXR write).
        dt2 = metrofarm(["render", SCENE, "--algo", algo, "--spp", "2", "-o", out, "--quiet"] + SIZE)
        dt10 = metrofarm(["render", SCENE, "--algo", algo, "--spp", "10", "-o", out,
                          "--quiet"] + SIZE)
        per = max((dt10 - dt2) / 8.0, 1e-4)
        spp = max(1, int(round((seconds - max(dt2 - 2.0 * per, 0.0)) / per)))
        dt = metrofarm(["render", SCENE, "--algo", algo, "--spp", str(spp), "-o", out,
                        "--quiet"] + SIZE)
        work = "%d spp in %.1f s" % (spp, dt)
    else:
        args = ["render", SCENE, "--algo", algo, "--time", str(seconds), "-o", out,
                "--quiet"] + SIZE
        if algo == "pssmlt":
            args.append("--in-process")
        dt = metrofarm(args)
        with open(os.path.splitext(out)[0] + ".json") as f:
            rep = json.load(f)
        work = "%.0f mutations/pixel (%.2f M/s) in %.1f s" % (
            rep["mutations_per_pixel"], rep["mutations_per_second"] / 1e6, dt)
    return work, compare(out, reference)


def peer(binary, algo, seconds, tmp, reference):
    pfm, png = os.path.join(tmp, "peer-%s.pfm" % algo), os.path.join(tmp, "peer-%s.png" % algo)
    cmd = [binary, "-t", "2", "-s", "1", "--spp", "65535", "--timeout", "%ds" % seconds,
           "-e", pfm, "-o", png, os.path.join(PEER_SCENES, PEER_FILES[algo])]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.monotonic() - t0
    if r.returncode != 0 or not os.path.exists(pfm):
        sys.exit("%s failed (%d):\n%s" % (" ".join(cmd), r.returncode, r.stderr[-2000:]))
    # The peer prints its progress as "... N/65535 spp ..."; the last one is
    # what it reached (mutations per pixel for its MLT integrators).
    counts = re.findall(r"(\d+)\s*/\s*65535", r.stdout + r.stderr)
    work = ("%s spp in %.1f s" % (counts[-1], dt)) if counts else ("%.1f s" % dt)
    return work, compare(pfm, reference)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--peer", help="the peer's binary (tungsten); without it, its earlier figures")
    ap.add_argument("--seconds", type=int, default=30)
    ap.add_argument("--reference", default=PUBLISHED)
    ap.add_argument("--algorithms", default="pt,bdpt,pssmlt,mmlt")
    ap.add_argument("--out", help="also write the table to this Markdown file")
    a = ap.parse_args()
    for path in (SCENE, a.reference):
        if not os.path.exists(path):
            sys.exit("run.py: %s is missing" % path)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in a.algorithms.split(","):
            if algo not in PEER_FIGURES:
                sys.exit("run.py: unknown algorithm %s (pt, bdpt, pssmlt, mmlt)" % algo)
            if a.peer:
                p_work, p_m = peer(a.peer, algo, a.seconds, tmp, a.reference)
                p_rel = p_m["relmse_rgb"]
            else:
                p_work, p_rel = PEER_FIGURES[algo]
                p_work += " (earlier run)"
            m_work, m = ours(algo, a.seconds, tmp, a.reference)
            row = {"algorithm": algo, "peer": p_work, "peer_relmse": p_rel, "metrofarm": m_work,
                   "relmse": m["relmse_rgb"], "relmse_luminance": m["relmse"],
                   # The earlier figures are of 30-s runs: another budget has no ratio.
                   "ratio": m["relmse_rgb"] / p_rel if a.peer or a.seconds == 30 else None}
            print(json.dumps(row), flush=True)
            rows.append(row)
    load = os.getloadavg()
    lines = ["%d s each, 256x256, 2 threads; load average %.1f / %.1f / %.1f at the end; "
             "reference %s" % (a.seconds, load[0], load[1], load[2], os.path.basename(a.reference)),
             "",
             "| algorithm | peer | peer relMSE | metrofarm | metrofarm relMSE (luminance) "
             "| metrofarm ÷ peer |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        ratio = "%.2f" % r["ratio"] if r["ratio"] is not None else "n/a (not 30 s)"
        lines.append("| %s | %s | %.3g | %s | %.3g (%.3g) | %s |" % (
            r["algorithm"], r["peer"], r["peer_relmse"], r["metrofarm"], r["relmse"],
            r["relmse_luminance"], ratio))
    print("\n".join(lines))
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
