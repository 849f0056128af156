#!/usr/bin/env bash
# One-time set-up on a fresh Debian machine: the system libraries libsumo links against, then the
# package with its test extras. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")"
missing=()
for lib in libGL.so.1 libX11.so.6 libXext.so.6 libXrender.so.1 libxcb.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || missing+=("$lib")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq && apt-get install -y -qq libgl1 libx11-6 libxext6 libxrender1 libxcb1 >/dev/null
  else
    echo "setup.sh: libsumo needs ${missing[*]}: run 'sudo apt-get install libgl1 libx11-6 libxext6 libxrender1 libxcb1'" >&2
    exit 1
  fi
fi
# torch: the CPU build first (the 2.13.0 wheel on this machine's index), unless a torch is already installed;
# left to pip, torch>=2.4 would pull a multi-GB CUDA build.
python -c "import torch" 2>/dev/null || python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[test]"
