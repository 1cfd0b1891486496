"""The machine's own ceiling for 2 workers: 8 equal pure-numpy tasks, serial against a 2-worker
joblib (loky) pool, start-up included. Compare the runner's speed-up with it.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/parallel_ceiling.py
"""

import time

import numpy as np
from joblib import Parallel, delayed


def work(_: int) -> float:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    t0 = time.perf_counter()
    a = np.random.default_rng(0).normal(size=(300, 300))
    x = 0.0
    for _ in range(2000):
        x += float(np.linalg.norm(a @ a))
    return time.perf_counter() - t0


if __name__ == "__main__":
    t0 = time.perf_counter()
    [work(i) for i in range(8)]
    serial = time.perf_counter() - t0
    t0 = time.perf_counter()
    Parallel(n_jobs=2)(delayed(work)(i) for i in range(8))
    par = time.perf_counter() - t0
    print(f"serial {serial:.2f} s, 2 workers {par:.2f} s, speed-up {serial / par:.2f}")
