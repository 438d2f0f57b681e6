#!/usr/bin/env python3
"""The dashboard's cost to the coordinator (docs/BENCHMARKS.md, "The
dashboard's cost"): a coordinator with --http, one worker and one job, then
three phases of equal length: no browser, N browsers polling as the
dashboard does with a token (the job's JSON every 1.5 s and its image when
the statistics moved), and N browsers on the event stream (the job's JSON
at every snapshot, the image when the statistics moved). Per phase: the
coordinator's CPU share (utime + stime from /proc), the bytes per second
the browsers received, and the loop's lag from /metrics.

    bench/http_pollers.py BUILD_DIR [browsers=10] [seconds=30] [resolution=256]
"""
import atexit
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

build = sys.argv[1]
browsers = int(sys.argv[2]) if len(sys.argv) > 2 else 10
phase_s = float(sys.argv[3]) if len(sys.argv) > 3 else 30.0
res = int(sys.argv[4]) if len(sys.argv) > 4 else 256
here = os.path.dirname(os.path.abspath(__file__))
tmp = tempfile.mkdtemp(prefix="mf-httpbench-")


def wait_file(path):
    for _ in range(200):
        if os.path.exists(path) and open(path).read().strip():
            return int(open(path).read())
        time.sleep(0.05)
    raise SystemExit("no port file " + path)


coord = subprocess.Popen(
    [f"{build}/coordinator/metrofarm-coordinator", "--listen", "127.0.0.1:0", "--data-dir",
     f"{tmp}/data", "--port-file", f"{tmp}/port", "--http", "127.0.0.1:0", "--http-port-file",
     f"{tmp}/hport", "--pool-threads", "1"], stdout=subprocess.DEVNULL, stderr=open(f"{tmp}/coord.log", "w"))
port, hport = wait_file(f"{tmp}/port"), wait_file(f"{tmp}/hport")
worker = subprocess.Popen(
    [f"{build}/worker/metrofarm-worker", "--coordinator", f"127.0.0.1:{port}", "--threads", "1",
     "--name", "w1", "--cache-dir", f"{tmp}/cache"], stdout=subprocess.DEVNULL,
    stderr=open(f"{tmp}/w1.log", "w"))
atexit.register(lambda: [p.kill() for p in (coord, worker) if p.poll() is None])
job = subprocess.check_output(
    [f"{build}/cli/metrofarm", "--coordinator", f"127.0.0.1:{port}", "submit",
     f"{here}/../scenes/cornell-box.json", "--resolution", f"{res}x{res}", "--time",
     str(int(3.5 * phase_s + 30)), "--seed", "1"], text=True).strip()
base = f"http://127.0.0.1:{hport}"


def get(path):
    with urllib.request.urlopen(base + path, timeout=30) as r:
        return r.read()


def cpu_seconds():
    f = open(f"/proc/{coord.pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def lag():
    m = {}
    for line in get("/metrics").decode().splitlines():
        if line.startswith("metrofarm_event_loop_lag_seconds_"):
            k, v = line.rsplit(" ", 1)
            m[k] = float(v)
    return m


stop = threading.Event()
received = [0] * browsers


def poller(i):
    trace = -1
    while not stop.is_set():
        t0 = time.monotonic()
        body = get(f"/api/v1/jobs/{job}")
        received[i] += len(body)
        n = len(json.loads(body)["trace"])
        if n != trace:
            trace = n
            received[i] += len(get(f"/api/v1/jobs/{job}/image.png"))
        stop.wait(max(0.0, 1.5 - (time.monotonic() - t0)))


def streamer(i):
    trace = -1
    with urllib.request.urlopen(f"{base}/api/v1/jobs/{job}/events", timeout=30) as r:
        while not stop.is_set():
            line = r.readline()
            if not line:
                return
            received[i] += len(line)
            if line.startswith(b"data: "):
                n = len(json.loads(line[6:])["trace"])
                if n != trace:
                    trace = n
                    received[i] += len(get(f"/api/v1/jobs/{job}/image.png"))


def phase(name, target):
    global received
    received = [0] * browsers
    stop.clear()
    threads = [threading.Thread(target=target, args=(i,), daemon=True)
               for i in range(browsers if target else 0)]
    for t in threads:
        t.start()
    l0, c0, t0 = lag(), cpu_seconds(), time.monotonic()
    time.sleep(phase_s)
    l1, c1, t1 = lag(), cpu_seconds(), time.monotonic()
    stop.set()
    for t in threads:
        t.join(timeout=35)
    dt = t1 - t0
    n = l1["metrofarm_event_loop_lag_seconds_count"] - l0["metrofarm_event_loop_lag_seconds_count"]
    s = l1["metrofarm_event_loop_lag_seconds_sum"] - l0["metrofarm_event_loop_lag_seconds_sum"]
    k = 'metrofarm_event_loop_lag_seconds_bucket{le="0.01"}'
    late = n - (l1[k] - l0[k])
    print(f"| {name} | {100 * (c1 - c0) / dt:.1f} | {sum(received) / dt / 1e3:.0f} | "
          f"{1e3 * s / max(n, 1):.2f} | {100 * late / max(n, 1):.1f} |", flush=True)


# The pool, then the first statistics (404 until the job is in a snapshot).
for _ in range(600):
    try:
        if len(json.loads(get(f"/api/v1/jobs/{job}")).get("trace", [])) >= 2:
            break
    except urllib.error.HTTPError:
        pass
    time.sleep(0.1)
print(f"job {job}: {res}x{res}, {browsers} browsers, {phase_s:g} s per phase; "
      f"load {os.getloadavg()[0]:.2f}", flush=True)
print("| browsers | coordinator CPU % | kB/s to browsers | mean loop lag ms | lag > 10 ms % |")
print("|---|---|---|---|---|")
phase("none", None)
phase(f"{browsers} polling (1.5 s)", poller)
phase(f"{browsers} on the event stream", streamer)
print(f"load after {os.getloadavg()[0]:.2f}")
worker.terminate()
worker.wait()
coord.terminate()
coord.wait()
subprocess.call(["rm", "-rf", tmp])
