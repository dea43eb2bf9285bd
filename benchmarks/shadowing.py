"""Benchmark of the shadowing fields (uavqirl.model.world.shadowing) on a large grid.

A 2 km x 2 km area of 100 x 100 cells (20 m), 100 users, sigma 8 dB, several correlation
distances. Each figure is the best of a few repeats (seconds, one process, warm), with the
circulant embedding's size and the peak of traced memory of one call.

    .venv/bin/python benchmarks/shadowing.py [--repeats N]
"""

from __future__ import annotations

import argparse
import platform
import time
import tracemalloc

from uavqirl.model.world.shadowing import embedding_eigenvalues, shadowing_fields

CELLS = (100, 100)
CELL_M = (20.0, 20.0)
USERS = 100
SIGMA_DB = 8.0
CORRELATIONS_M = (0.0, 20.0, 50.0, 100.0, 300.0, 1000.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"{CELLS[0]} x {CELLS[1]} cells of {CELL_M[0]:g} m, {USERS} users, "
          f"sigma {SIGMA_DB:g} dB")
    print(f"{'correlation_m':>14} {'embedding':>12} {'seconds':>9} {'peak MiB':>9}")
    for d in CORRELATIONS_M:
        shape = "-" if d == 0 else "x".join(map(str, embedding_eigenvalues(CELLS, CELL_M, d).shape))
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            shadowing_fields(CELLS, CELL_M, SIGMA_DB, d, 0, USERS)
            best = min(best, time.perf_counter() - start)
        tracemalloc.start()
        shadowing_fields(CELLS, CELL_M, SIGMA_DB, d, 0, USERS)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"{d:>14g} {shape:>12} {best:>9.3f} {peak / 2**20:>9.1f}")


if __name__ == "__main__":
    main()
