"""First-call (compile) time of round 5's two changed kernels on their own (issue 16).

``points.fk_point_log_g`` (the stage FK with its likelihood) and
``rom.within_anatomical_joints`` (the stage check), each called once on tiny inputs.
Run with an empty cache for the cold figures::

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=$PWD python docs/issue-16/pf-round5-cold.py
"""

import time
import warnings

import numpy as np


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    from jointbench.models import limits
    from jointbench.models.kernels import kinematics, points
    from jointbench.models.kernels import rom as rom_kernels
    from jointbench.models.skeleton import Skeleton

    chain = kinematics.chain_constants(Skeleton.default())
    thetas = np.zeros((10, 19))
    summed = np.array([1, 2], dtype=np.int64)
    whitening = np.tile(np.eye(3), (12, 1, 1))
    t0 = time.perf_counter()
    points.fk_point_log_g(thetas, chain, kinematics.limb_levels(summed), np.zeros(36), summed,
                          whitening, np.zeros(12), points.GAUSSIAN, 4.0)  # fmt: skip
    print(f"points.fk_point_log_g: first call {time.perf_counter() - t0:.2f} s")
    rom = limits.RangeOfMotion.healthy_adult()
    t0 = time.perf_counter()
    rom_kernels.within_anatomical_joints(thetas, rom, rom_kernels.joint_flags(np.arange(11, 15)))
    print(f"rom.within_anatomical_joints: first call {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
