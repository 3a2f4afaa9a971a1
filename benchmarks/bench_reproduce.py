"""Time `pamarm reproduce` (the `make demo` command): once with an empty numba cache (a fresh
clone compiles the kernel) and once warm. The target is well under two minutes on 2 cores.

    .venv/bin/python benchmarks/bench_reproduce.py
"""

import os
import subprocess
import sys
import tempfile
import time


def run(out: str, env: dict) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pamarm.cli", "reproduce", "--quiet", "--out", out], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cold_env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(tmp, "numba-cache"))
        cold = run(os.path.join(tmp, "cold"), cold_env)
        warm = run(os.path.join(tmp, "warm"), cold_env)
    print(f"pamarm reproduce (51-case sweep + 6 sensitivity sweeps + figures + report): "
          f"cold cache {cold:.1f} s, warm {warm:.1f} s")


if __name__ == "__main__":
    main()
