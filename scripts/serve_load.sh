#!/usr/bin/env bash
# Load test of `clothsort serve` on loopback: a fixed number of requests, under a timeout.
#
#   bash scripts/serve_load.sh                 # the Rust bench (benches/serve.rs): warm p50/p99
#                                              # and throughput vs a cold `classify`, 640x480
#                                              # and 1632x2464, CPU backend
#   SERVE_BENCH_GPU=1 bash scripts/serve_load.sh   # also the GPU backend (lavapipe if no GPU)
#   MODEL=m.model FRAME=f.png bash scripts/serve_load.sh   # with `oha` on PATH: oha against
#                                              # a server started here on that model
#
# Knobs: SERVE_BENCH_REQUESTS (40), SERVE_BENCH_COLD (5), SERVE_BENCH_MODEL, LIMIT_S (900),
# and for oha: REQUESTS (200), CONCURRENCY (4).
set -euo pipefail
cd "$(dirname "$0")/.."
LIMIT_S=${LIMIT_S:-900}

if [[ -n "${MODEL:-}" && -n "${FRAME:-}" ]] && command -v oha >/dev/null; then
    cargo build --release --bin clothsort
    log=$(mktemp)
    timeout "$LIMIT_S" target/release/clothsort serve --model "$MODEL" --listen 127.0.0.1:0 \
        --backend "${BACKEND:-cpu}" 2>"$log" &
    server=$!
    trap 'kill "$server" 2>/dev/null || true; rm -f "$log"' EXIT
    for _ in $(seq 600); do
        addr=$(sed -n 's/^clothsort serve: listening on //p' "$log")
        [[ -n "$addr" ]] && break
        sleep 0.1
    done
    [[ -n "$addr" ]] || { cat "$log"; exit 1; }
    timeout "$LIMIT_S" oha --no-tui -n "${REQUESTS:-200}" -c "${CONCURRENCY:-4}" -m POST \
        -T application/octet-stream -D "$FRAME" "$addr/v1/classify"
    exit 0
fi

timeout "$LIMIT_S" nice -n 19 cargo bench --bench serve
