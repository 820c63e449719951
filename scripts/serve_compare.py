#!/usr/bin/env python3
"""Compares clothsort binaries (say, before and after a change) on one frame: the warm
server's p50 against a cold `classify` process per frame, in interleaved rounds so that all
binaries see the same machine load. Loopback only, bounded in requests and time; standard
library only.

    python3 scripts/serve_compare.py --model stereo.model --frame tests/data/cloD01158.png \\
        /tmp/clothsort-before target/release/clothsort
"""
import argparse
import http.client
import statistics
import subprocess
import sys
import time


def wait_for(port, server, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.poll() is not None:
            sys.exit(f"serve exited with status {server.returncode}")
        try:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            c.request("GET", "/v1/health")
            c.getresponse().read()
            return
        except OSError:
            time.sleep(0.1)
    sys.exit(f"serve did not answer on port {port} within {timeout_s} s")


def warm_latencies(binary, a, frame, port):
    args = [binary, "serve", "--model", a.model, "--backend", a.backend,
            "--listen", f"127.0.0.1:{port}"]
    server = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(port, server)
        ms = []
        for i in range(a.requests + 1):  # the first request warms what is built lazily
            t = time.perf_counter()
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=a.timeout)
            c.request("POST", "/v1/classify", body=frame)
            r = c.getresponse()
            body = r.read()
            if r.status != 200:
                sys.exit(f"{binary}: HTTP {r.status}: {body[:200]!r}")
            if i:
                ms.append((time.perf_counter() - t) * 1e3)
        return ms
    finally:
        server.terminate()
        server.wait(timeout=30)


def cold_p50(binary, a, backend):
    ms = []
    for _ in range(a.cold):
        args = [binary, "classify", "--model", a.model, a.frame]
        if backend:
            args += ["--backend", backend]
        t = time.perf_counter()
        subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=a.timeout)
        ms.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ms)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("binaries", nargs="+")
    p.add_argument("--model", required=True)
    p.add_argument("--frame", required=True)
    p.add_argument("--backend", default="cpu", choices=["cpu", "gpu"])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--requests", type=int, default=20)
    p.add_argument("--cold", type=int, default=5)
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per request")
    p.add_argument("--port", type=int, default=8475)
    a = p.parse_args()
    frame = open(a.frame, "rb").read()
    keys = ("warm", "cold_same", "cold_auto")
    runs = {b: {k: [] for k in keys} for b in a.binaries}
    latencies = {b: [] for b in a.binaries}
    for _ in range(a.rounds):
        for b in a.binaries:
            ms = warm_latencies(b, a, frame, a.port)
            latencies[b] += ms
            runs[b]["warm"].append(statistics.median(ms))
            runs[b]["cold_same"].append(cold_p50(b, a, a.backend))
            runs[b]["cold_auto"].append(cold_p50(b, a, None))
    for b in a.binaries:
        warm, same, auto = (statistics.median(runs[b][k]) for k in keys)
        every = sorted(latencies[b])
        p99 = every[min(len(every) - 1, round(0.99 * (len(every) - 1)))]
        # Sequential requests: one at a time, so the rate is one over the mean latency.
        rate = 1e3 / statistics.mean(every)
        print(f"{b}: warm p50 {warm:.1f} ms, p99 {p99:.1f} ms, {rate:.2f} frames/s sequential"
              f" | cold {a.backend} {same:.1f} ms ({same / warm:.2f}x)"
              f" | cold auto {auto:.1f} ms ({auto / warm:.2f}x)")


if __name__ == "__main__":
    main()
