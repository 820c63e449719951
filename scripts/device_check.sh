#!/usr/bin/env bash
# The GPU checks of a machine with a real GPU and no Rust toolchain, in one bounded run:
# check-gpu on the bundled CTU frames, `features --profile` per backend and frame size, then
# the warm server against cold `classify` per frame
# (scripts/serve_compare.py) for 640x480 and 1632x2464 frames on the GPU and CPU backends.
#
#   bash scripts/device_check.sh BINARY MODEL [OUTDIR]
#
# BINARY: a release build of clothsort (strip it: ~16 MB); MODEL: a trained model (the
# README's stereo.model). Results go to OUTDIR (default: $OUT, else ./device-check), one file
# per step, so a step that runs out of time keeps what the others wrote. Needs python3 (and
# Pillow for the 1632x2464 frame, skipped without it) and a Vulkan loader with the GPU's
# driver; with .gl/*.deb present (libvulkan1 and friends) they are unpacked first.
set -uo pipefail
cd "$(dirname "$0")/.."
bin=$(realpath "$1")
model=$(realpath "$2")
out=${3:-${OUT:-device-check}}
mkdir -p "$out"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}" PYTHONUNBUFFERED=1

if compgen -G ".gl/*.deb" >/dev/null; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
    export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
fi

step() { # name seconds command...
    local name=$1 seconds=$2
    shift 2
    echo "== $name"
    timeout "$seconds" "$@" >"$out/$name.txt" 2>&1
    echo "rc=$?" >>"$out/$name.txt"
    cat "$out/$name.txt"
}

step machine 20 bash -c 'nvidia-smi -L; nproc; "$0" --version' "$bin"
step check_gpu 120 "$bin" check-gpu --model "$model"
step check_gpu_json 120 "$bin" check-gpu --model "$model" --json

polo=tests/data/cloD01158.png
big="$(mktemp -d)/polo_1632x2464.png"
python3 - "$polo" "$big" <<'EOF' || echo "no Pillow: the 1632x2464 frame is skipped"
import sys
from PIL import Image
Image.open(sys.argv[1]).resize((1632, 2464), Image.NEAREST).save(sys.argv[2])
EOF

# The per-frame GPU profile (dispatches, submissions, round trips, bytes each way, and each
# stage's device time from timestamp queries: `gpu_pass_ms`) and the
# stage times, on both backends at both sizes; three runs each, the last one warm on disk.
profile() { # name backend frame
    step "$1" 120 bash -c 'for i in 1 2 3; do "$0" features "$2" --backend "$1" --profile; done' \
        "$bin" "$2" "$3"
}
profile profile_gpu_640 gpu "$polo"
profile profile_cpu_640 cpu "$polo"
if [ -f "$big" ]; then
    profile profile_gpu_1632 gpu "$big"
    profile profile_cpu_1632 cpu "$big"
fi

compare() { # name backend frame rounds requests cold seconds
    step "$1" "$7" python3 scripts/serve_compare.py "$bin" --model "$model" --frame "$3" \
        --backend "$2" --rounds "$4" --requests "$5" --cold "$6"
}
compare serve_gpu_640 gpu "$polo" 2 30 5 200
compare serve_cpu_640 cpu "$polo" 2 30 5 150
if [ -f "$big" ]; then
    compare serve_gpu_1632 gpu "$big" 1 10 3 150
    compare serve_cpu_1632 cpu "$big" 1 10 3 150
fi
