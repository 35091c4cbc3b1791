"""Parallel estimation of the tabular MountainCar model: cells split over Ray tasks, each stepping
its own real MountainCar-v0. The sample streams are seeded per cell, so the counts equal the serial
estimator's for the same seed."""
from __future__ import annotations

import numpy as np
import ray

from distirl.actors.cluster import ensure_ray
from distirl.envs import mountaincar as mc


@ray.remote(num_cpus=1)
def _chunk_counts(cells: list[int], samples_per_cell: int, seed: int) -> np.ndarray:
    return mc.sample_cell_transitions(cells, samples_per_cell, seed)


def estimate_counts_ray(samples_per_cell: int, seed: int, *, workers: int = 2,
                        address: str | None = None) -> np.ndarray:
    """Transition counts (400, 3, 401) gathered by ``workers`` Ray tasks (starts Ray if needed)."""
    ensure_ray(address)
    chunks = np.array_split(np.arange(mc.N_CELLS), max(1, workers))
    refs = [_chunk_counts.remote([int(c) for c in chunk], samples_per_cell, seed)
            for chunk in chunks if len(chunk)]
    return np.concatenate(ray.get(refs), axis=0)
