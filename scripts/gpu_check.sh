#!/usr/bin/env bash
# CUDA check, for when a GPU machine is lent: the CUDA tests and the benchmark on the GPU, in
# under 10 minutes. From the repository root (with tgo installed):   bash scripts/gpu_check.sh
# Writes bench_cuda_f32.json and bench_cuda_f64.json into $OUT (default: the current folder).
set -uo pipefail
OUT="${OUT:-.}"
PY="${PYTHON:-python}"
"$PY" -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print('cuda:', torch.cuda.get_device_name(), 'torch', torch.__version__)" || exit 1
# 1. CPU-vs-CUDA equality tests (kinematics, banded solve, planar plans, a float32 Panda batch, tgo plan --device cuda,
#    the compiled evaluation captured as a CUDA graph)
timeout 300 "$PY" -m pytest -q tests/test_cuda.py tests/test_distribution.py tests/test_cli.py -k "cuda or CUDA or device"
status=$?
# 2. the benchmark on CUDA
timeout 240 "$PY" scripts/bench.py device=cuda dtype=float32 peer=false repeats=5 'batch_sizes=[1,16,64,256,1024]' out="$OUT/bench_cuda_f32.json" || status=1
timeout 120 "$PY" scripts/bench.py device=cuda dtype=float64 quick=true peer=false out="$OUT/bench_cuda_f64.json" || status=1
exit $status
