#!/usr/bin/env python3
"""Error against run time for one scene: PT, BDPT, PSSMLT, MMLT and the
embedded farm (MMLT with 1 and 2 local workers: farm-1, farm-2; PSSMLT with
farm-pssmlt-N) at doubling time budgets.

  bench/error_vs_time/run.py --scene S --reference REF.exr --out DIR
      [--budgets 2,4,8,16,32] [--mask-above L] [--name NAME] [--resolution WxH]
  bench/error_vs_time/run.py --scene S --make-reference REF.exr --algo bdpt --spp N
      [--resolution WxH] [--seed K] [--check-spp M] [--mask-above L]
  bench/error_vs_time/run.py --scene S --plot-only DIR/NAME.csv

An algorithm name may end in "+caustics" or "-caustics" (e.g.
bdpt+caustics, mmlt-caustics): the run then passes --caustics on or off
(docs/mcmc.md, "The caustic pass"); without either the default (auto).
PT or BDPT with the pass give half the budget to each: spp and the
pass's iterations are sized from calibration runs of each (two for the
spp, so that the start-up cancels).

For each run it records the true relMSE (epsilon 0.01), MSE and SMAPE
against the reference (`metrofarm compare`: non-finite reference pixels and,
with --mask-above, directly seen emitters plus a 3-pixel ring are left out;
no other outlier is trimmed), and for MCMC runs the report's own estimated
relMSE, its jackknife standard error, the ratio estimated / true,
the report's whole estimate (est_relmse_total: est_rel_error squared, with
se(b*)/b* and any pass's error in quadrature),
whether the report called the estimate mature, and max R-hat. The same
relMSE over all pixels (no mask) is recorded too: the estimate is a mean
over every pixel of the film, so only the unmasked truth measures the same
quantity (with a metrofarm reference, which renders the emitters as the
runs do). PT and BDPT
have no time budget: their samples per pixel are sized from a short calibration run and the measured wall time is
what is plotted. Writes DIR/NAME.csv and, with python3-matplotlib,
DIR/NAME-error.png and DIR/NAME-estimate.png.

The reference is noisy too: a run's measured relMSE is its own plus the
reference's (their errors are independent). --check-spp M renders a second,
independent reference at M spp (seed + 1) and compares the two: with
relMSE proportional to 1 / spp, the first one's own relMSE is the measured
one over (1 + N / M). It is written to REF.json beside the reference, and
the runs subtract it from their measured relMSE (the columns relmse_ref and
ratio_corrected; ratio stays estimated / measured).

Needs Debian's python3-numpy and python3-matplotlib for the plots."""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CLI = os.environ.get("METROFARM_CLI", os.path.join(ROOT, "build", "cli", "metrofarm"))


def run(args):
    t0 = time.monotonic()
    r = subprocess.run([CLI] + args, capture_output=True, text=True)
    dt = time.monotonic() - t0
    if r.returncode not in (0, 4):
        sys.exit("metrofarm %s failed (%d):\n%s" % (" ".join(args), r.returncode, r.stderr))
    return dt


def compare(image, reference, mask_above):
    args = [CLI, "compare", image, reference]
    if mask_above is not None:
        args += ["--mask-above", str(mask_above)]
    r = subprocess.run(args, capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def report(path):
    with open(path) as f:
        r = json.load(f)
    conv = r.get("convergence", {})
    se = conv.get("est_relmse_se")
    total = r.get("est_rel_error")
    return (conv.get("est_relmse", float("nan")), conv.get("max_rhat", float("nan")),
            float("nan") if se is None else se, conv.get("estimate_mature", False),
            float("nan") if total is None else total * total)


def check_reference(a, size, seconds):
    """Measures the reference's own relMSE against an independent render at
    --check-spp and writes it to REF.json."""
    with tempfile.TemporaryDirectory() as tmp:
        other = os.path.join(tmp, "check.exr")
        dt = run(["render", a.scene, "--algo", a.algo, "--spp", str(a.check_spp), "-o", other,
                  "--quiet", "--seed", str(a.seed + 1)] + size)
        share = 1.0 + a.spp / a.check_spp
        info = {"algo": a.algo, "spp": a.spp, "seed": a.seed, "seconds": round(seconds, 1),
                "check_spp": a.check_spp, "check_seconds": round(dt, 1), "mask_above": a.mask_above}
        for key, mask in (("relmse_self", a.mask_above), ("relmse_self_all", None)):
            m = compare(other, a.make_reference, mask)
            info[key] = m["relmse"] / share
            info[key.replace("relmse", "pixels")] = m["pixels_used"]
    with open(os.path.splitext(a.make_reference)[0] + ".json", "w") as f:
        json.dump(info, f, indent=2)
    print("reference's own relMSE: %.3g (masked), %.3g (all pixels)" %
          (info["relmse_self"], info["relmse_self_all"]))


def reference_noise(reference, mask_above):
    """The reference's own relMSE (masked, all pixels) from its REF.json, or zeros."""
    path = os.path.splitext(reference)[0] + ".json"
    if not os.path.exists(path):
        return 0.0, 0.0
    with open(path) as f:
        info = json.load(f)
    if info.get("mask_above") != mask_above:
        sys.exit("%s was measured with --mask-above %s, the runs use %s" %
                 (path, info.get("mask_above"), mask_above))
    return info["relmse_self"], info["relmse_self_all"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", required=True)
    ap.add_argument("--reference")
    ap.add_argument("--make-reference")
    ap.add_argument("--algo", default="bdpt")
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "error-vs-time"))
    ap.add_argument("--name")
    ap.add_argument("--budgets", default="2,4,8,16,32")
    ap.add_argument("--mask-above", type=float)
    ap.add_argument("--algorithms", default="pt,bdpt,pssmlt,mmlt,farm-1,farm-2")
    ap.add_argument("--plot-only", help="redraw the plots of an existing CSV")
    ap.add_argument("--resolution", help="WxH for every render (the scene's when absent)")
    ap.add_argument("--seed", type=int, default=0, help="--make-reference only")
    ap.add_argument("--check-spp", type=int, help="--make-reference only: the noise check's spp")
    ap.add_argument("--run-seed", type=int,
                    help="the MCMC runs' --seed (the renderer's default when absent), so that "
                         "repeated runs are independent")
    a = ap.parse_args()
    size = ["--resolution", a.resolution] if a.resolution else []

    if a.plot_only:
        with open(a.plot_only) as f:
            rows = [dict(r) for r in csv.DictReader(f)]
        for r in rows:
            for k in ("seconds", "relmse", "mse", "smape", "est_relmse", "max_rhat"):
                r[k] = float(r[k])
            for k in ("est_relmse_se", "ratio"):
                r[k] = float(r.get(k, "nan") or "nan")
        plot(rows, os.path.splitext(a.plot_only)[0])
        return

    if a.make_reference:
        dt = run(["render", a.scene, "--algo", a.algo, "--spp", str(a.spp), "-o",
                  a.make_reference, "--quiet", "--seed", str(a.seed)] + size)
        print("reference %s: %s %d spp in %.0f s" % (a.make_reference, a.algo, a.spp, dt))
        if a.check_spp:
            check_reference(a, size, dt)
        return

    name = a.name or os.path.splitext(os.path.basename(a.scene))[0]
    os.makedirs(a.out, exist_ok=True)
    budgets = [float(b) for b in a.budgets.split(",")]
    ref_noise, ref_noise_all = reference_noise(a.reference, a.mask_above)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run.exr")
        for name_algo in a.algorithms.split(","):
            algo, extra = name_algo, list(size)
            for suffix, mode in (("+caustics", "on"), ("-caustics", "off")):
                if name_algo.endswith(suffix):
                    algo, extra = name_algo[:-len(suffix)], ["--caustics", mode] + size
            rate, it_rate = None, None
            with_pass = algo in ("pt", "bdpt") and name_algo.endswith("+caustics")
            if algo in ("pt", "bdpt"):
                # Two runs, so that the start-up (loading the scene, the BVH:
                # seconds on a large scene) cancels out of the rate.
                calib = ["--caustics", "off"] + size if with_pass else extra
                dts = [run(["render", a.scene, "--algo", algo, "--spp", str(spp), "-o", out,
                            "--quiet"] + calib) for spp in (2, 6)]
                rate = 4 / max(dts[1] - dts[0], 0.05)  # spp per second
                startup = max(dts[0] - 2 / rate, 0.0)
            if with_pass:
                it0 = 4
                dt1 = run(["render", a.scene, "--algo", algo, "--spp", "1", "-o", out, "--quiet",
                           "--caustic-iterations", str(it0)] + extra)
                it_rate = it0 / max(dt1 - startup - 1.0 / rate, 0.05)  # iterations per second
            for budget in budgets:
                est, rhat, est_se, mature = float("nan"), float("nan"), float("nan"), ""
                est_total = float("nan")
                if rate is not None:
                    share = 0.5 if with_pass else 1.0
                    spp = max(1, int(round(rate * share * budget)))
                    its = []
                    if with_pass:
                        its = ["--caustic-iterations", str(max(1, int(round(it_rate * share *
                                                                              budget))))]
                    dt = run(["render", a.scene, "--algo", algo, "--spp", str(spp), "-o", out,
                              "--quiet"] + extra + its)
                else:
                    # farm-N is MMLT on N local workers, farm-pssmlt-N PSSMLT on them.
                    kind = "pssmlt" if algo.startswith("pssmlt") or algo.startswith(
                        "farm-pssmlt") else "mmlt"
                    args = ["render", a.scene, "--algo", kind, "--time", str(budget), "-o", out,
                            "--quiet"] + extra
                    if a.run_seed is not None:
                        args += ["--seed", str(a.run_seed)]
                    if algo.startswith("farm"):
                        args += ["--workers", algo.split("-")[-1]]
                    else:
                        args += ["--in-process"]
                    dt = run(args)
                    est, rhat, est_se, mature, est_total = report(os.path.join(tmp, "run.json"))
                m = compare(out, a.reference, a.mask_above)
                m_all = compare(out, a.reference, None)
                true = m["relmse"] - ref_noise
                true_all = m_all["relmse"] - ref_noise_all
                row = {"scene": name, "algorithm": name_algo, "budget_s": budget,
                       "seconds": round(dt, 3), "relmse": m["relmse"], "mse": m["mse"],
                       "smape": m["smape"], "est_relmse": est, "max_rhat": rhat,
                       "pixels_used": m["pixels_used"], "est_relmse_se": est_se,
                       "ratio": est / m["relmse"] if m["relmse"] > 0 else float("nan"),
                       "estimate_mature": mature, "relmse_ref": ref_noise,
                       "ratio_corrected": est / true if true > 0 else float("nan"),
                       "relmse_all": m_all["relmse"], "relmse_ref_all": ref_noise_all,
                       "ratio_all_corrected": est / true_all if true_all > 0 else float("nan"),
                       "est_relmse_total": est_total}
                rows.append(row)
                print(json.dumps(row), flush=True)
    csv_path = os.path.join(a.out, name + ".csv")
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    print("wrote", csv_path)
    plot(rows, os.path.join(a.out, name))


def plot(rows, base):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("no matplotlib: plots skipped")
        return
    algos = []
    for r in rows:
        if r["algorithm"] not in algos:
            algos.append(r["algorithm"])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ys = sorted(r["relmse"] for r in rows if r["relmse"] > 0)
    median = ys[len(ys) // 2]
    top = 1e3 * median  # points above are drawn at the top edge and named
    for algo in algos:
        pts = [(r["seconds"], r["relmse"]) for r in rows if r["algorithm"] == algo]
        line = ax.plot([p[0] for p in pts], [min(p[1], top) for p in pts], "o-", label=algo)
        for x, y in pts:
            if y > top:
                ax.annotate("%s: %.2g (off scale)" % (algo, y), (x, top), fontsize=7,
                            xytext=(5, -12), textcoords="offset points",
                            color=line[0].get_color())
    xs = [r["seconds"] for r in rows]
    x0, x1 = min(xs), max(xs)
    kept = [y for y in ys if y <= top]
    y0 = math.exp(sum(math.log(y) for y in kept) / len(kept))
    xm = math.exp(0.5 * (math.log(x0) + math.log(x1)))
    ax.plot([x0, x1], [y0 * xm / x0, y0 * xm / x1], "k--", lw=1, label="slope -1")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall seconds (2 cores)")
    ax.set_ylabel("relMSE vs reference")
    ax.set_title(os.path.basename(base))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(base + "-error.png", dpi=110)
    plt.close(fig)

    mc = [r for r in rows if not math.isnan(r["est_relmse"]) and r["relmse"] > 0]
    if not mc:
        return
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for algo in algos:
        pts = [(r["relmse"], r["est_relmse"]) for r in mc if r["algorithm"] == algo]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", label=algo)
    lo = min(min(r["relmse"], r["est_relmse"]) for r in mc)
    hi = max(max(r["relmse"], r["est_relmse"]) for r in mc)
    ax.plot([lo, hi], [lo, hi], "k-", lw=1, label="estimate = truth")
    ax.plot([lo, hi], [2 * lo, 2 * hi], "k:", lw=1, label="factor 2")
    ax.plot([lo, hi], [lo / 2, hi / 2], "k:", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("true relMSE")
    ax.set_ylabel("estimated relMSE (chain groups)")
    ax.set_title(os.path.basename(base))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(base + "-estimate.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
