#!/usr/bin/env python3
"""Runs every torch-dependent check under one kernel choice of torch (ctest: TorchKernels.*).

torch picks its CPU kernels by the CPU it runs on: ATen's vectorised code path
(ATEN_CPU_CAPABILITY = default, avx2, avx512) and MKL's code branch (MKL_CBWR = COMPATIBLE,
AVX2, AVX512). A test that holds only for the kernels of the developer's CPU is red on a user's.
This script forces one choice and runs the fixture check (tools/make_test_models.py --check) and
the whole pytest suite under it, so that one machine exercises what several CPUs would pick;
all but the two-rank DDP run (DDP_TEST), which the plain `pytest` entry runs once (both ranks use
the same kernels, so the choice cannot make their weights differ; its ranks' teardown is
python/train/cli.py's end_distributed_process), the documentation check (DOCS_TEST: it
compiles C++ snippets and runs no torch kernel) and the control bars (BARS_TEST: C++ closed
loops on CVODE, no torch kernel, two minutes a run).

    run_under_kernel_choice.py ATEN_CAPABILITY MKL_BRANCH

A choice this CPU cannot run (no AVX2+FMA, no AVX-512) exits with SKIP_CODE and says why.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SKIP_CODE = 77
ROOT = Path(__file__).resolve().parents[2]
DDP_TEST = "python/tests/test_training.py::test_ddp_two_cpu_ranks_end_with_identical_weights"
DOCS_TEST = "python/tests/test_docs.py"
BARS_TEST = "python/tests/test_control_bars.py"
# The CPU flags each choice needs (torch's AVX512 path needs F, BW, VL and DQ; MKL's alike).
NEEDS = {"default": set(), "avx2": {"avx2", "fma"}, "avx512": {"avx512f", "avx512bw", "avx512vl", "avx512dq"}}
MKL_BRANCHES = {"COMPATIBLE": "default", "AVX2": "avx2", "AVX512": "avx512"}


def cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def skip(reason: str) -> None:
    print(f"skipped: {reason}")
    sys.exit(SKIP_CODE)


def main() -> int:
    if len(sys.argv) != 3 or sys.argv[1] not in NEEDS or sys.argv[2] not in MKL_BRANCHES:
        print(f"usage: {sys.argv[0]} {{{','.join(NEEDS)}}} {{{','.join(MKL_BRANCHES)}}}", file=sys.stderr)
        return 2
    aten, mkl = sys.argv[1], sys.argv[2]
    flags = cpu_flags()
    for name, needed in (("ATEN_CPU_CAPABILITY=" + aten, NEEDS[aten]), ("MKL_CBWR=" + mkl, NEEDS[MKL_BRANCHES[mkl]])):
        missing = needed - flags
        if missing:
            skip(f"{name} needs CPU flags this CPU lacks: {' '.join(sorted(missing))}")
    env = dict(os.environ, ATEN_CPU_CAPABILITY=aten, MKL_CBWR=mkl)
    probe = subprocess.run([sys.executable, "-c", "import torch; print(torch.backends.cpu.get_cpu_capability(), "
                            "torch.backends.mkl.is_available())"], env=env, capture_output=True, text=True, check=True)
    capability, has_mkl = probe.stdout.split()
    if capability.lower() != aten:
        print(f"torch runs capability {capability} under ATEN_CPU_CAPABILITY={aten}", file=sys.stderr)
        return 1
    if mkl != "COMPATIBLE" and has_mkl != "True":
        skip(f"this torch build has no MKL, so MKL_CBWR={mkl} selects nothing")
    print(f"torch capability {capability}, MKL_CBWR={mkl} (MKL in torch: {has_mkl})", flush=True)
    checks = [[sys.executable, str(ROOT / "tools" / "make_test_models.py"), "--check"],
              [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(ROOT / "python" / "tests"),
               "--deselect", DDP_TEST, "--ignore", str(ROOT / DOCS_TEST), "--ignore", str(ROOT / BARS_TEST)]]
    for command in checks:
        result = subprocess.run(command, env=env, cwd=ROOT)
        if result.returncode != 0:
            print(f"failed under ATEN_CPU_CAPABILITY={aten} MKL_CBWR={mkl}: {' '.join(command)}", file=sys.stderr)
            return result.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
