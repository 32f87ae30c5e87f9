"""ctest Wheel.FreshVirtualEnvironment: `pip install .` as a user does it, and the package tested
where it lands.

1. builds the wheel with scikit-build-core (pyproject.toml), without Ipopt
   (PINNPID_BUILD_BASELINES=OFF: training and the controller need only the plants and CVODE);
2. makes a fresh virtual environment outside the source tree and installs the wheel there with
   its `train` extra, from no index: the dependencies (numpy, torch, scipy, tqdm) and pip itself
   are the project venv's, put on the new environment's path by a .pth file, so pip must find
   every requirement of the wheel's metadata satisfied and downloads nothing;
3. runs wheel_smoke.py and then the pytest suite (less the docs' C++ snippets, which use nothing
   of the wheel) with that environment's interpreter, from outside the tree and with no
   PYTHONPATH, so `import pinnpid` is the installed package.

    python wheel_test.py --source DIR --work DIR [--jobs N]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path


def run(cmd: list[str], **kwargs) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kwargs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", type=Path, required=True)
    parser.add_argument("--work", type=Path, required=True, help="wheel build tree and dist/ (kept between runs)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    args = parser.parse_args()
    dist = args.work / "dist"
    shutil.rmtree(dist, ignore_errors=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["CMAKE_BUILD_PARALLEL_LEVEL"] = str(args.jobs)
    # --no-build-isolation: the build requirements (scikit-build-core, pybind11) are the project
    # venv's, so the build needs no network either.
    run([sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps", "--disable-pip-version-check",
         "-w", str(dist), "-C", f"build-dir={args.work / 'build'}",
         "-C", "cmake.define.PINNPID_BUILD_BASELINES=OFF", str(args.source)], env=env)
    wheels = sorted(dist.glob("pinnpid-*.whl"))
    assert len(wheels) == 1, wheels

    with tempfile.TemporaryDirectory(prefix="pinnpid-wheel-") as tmp:
        venv = Path(tmp) / "venv"
        # --without-pip: ensurepip's own pip and old setuptools would shadow the project venv's
        # (torch requires setuptools >= 77); pip runs from the dependencies' path below and
        # installs into the running interpreter's environment, the new one.
        run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", str(venv)], env=env)
        python = venv / "bin" / "python"
        site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              check=True, capture_output=True, text=True).stdout.strip()
        Path(site, "pinnpid_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
        run([str(python), "-m", "pip", "install", "--no-index", "--disable-pip-version-check",
             f"{wheels[0]}[train]"], env=env, cwd=tmp)
        test_env = dict(env, PINNPID_SOURCE_DIR=str(args.source), OMP_NUM_THREADS="1")
        run([str(python), str(Path(__file__).with_name("wheel_smoke.py"))], env=test_env, cwd=tmp)
        # Less the docs' C++ snippets: they compile against the source tree's headers with the
        # build's flags (test_docs._build_flags), nothing of the wheel, as the plain pytest does.
        run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "not test_cpp_snippet_compiles",
             str(args.source / "python" / "tests")], env=test_env, cwd=tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
