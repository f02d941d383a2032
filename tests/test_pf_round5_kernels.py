"""Issue 16, round 5: the kernels that now read fewer columns give the same bits.

- ``points._fk_log_g_kernel`` loads only the columns its FK reads (the trunk's unless
  its rotations are carried, and each whole limb's four) and sums its points with the
  loops swapped (points outer): compared with the FK then the point sum of the path it
  replaced, with every column it must not read set to NaN.
- ``rom._anatomical_codes_some_kernel`` loads only the flagged joints' columns: the
  same codes with the other columns NaN, and the same as the whole-state kernel's where
  every joint is flagged.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.likelihoods import PointLikelihood, body_partitions
from jointbench.models import limits
from jointbench.models.kernels import kinematics, points
from jointbench.models.kernels import rom as rom_kernels
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import N_DOF, N_POINTS, Skeleton

LIMB_PARTITIONS = [p for p in body_partitions() if 0 not in p.dofs]


def _setting(density: str, seed: int):
    rng = np.random.default_rng(seed)
    skeleton = Skeleton.default()
    cov = np.diag(rng.uniform(1e-4, 4e-4, 3 * N_POINTS))
    pl = PointLikelihood(skeleton, cov, density, 4.0)
    code = points.GAUSSIAN if density == "gaussian" else points.STUDENT_T
    chain = kinematics.chain_constants(skeleton)
    thetas = rng.normal(0.0, 0.4, (150, N_DOF))  # two full blocks of 64 and a part
    y = forward_kinematics(skeleton, rng.normal(0.0, 0.4, (1, N_DOF)))[0]
    y += rng.normal(0.0, 0.02, y.shape)
    return skeleton, pl, code, chain, thetas, y


def _read_columns(levels: np.ndarray, with_trunk: bool) -> np.ndarray:
    """The columns the stage FK reads: the trunk's (unless carried), each whole limb's."""
    read = np.zeros(N_DOF, bool)
    read[:3] = with_trunk
    for k in range(4):
        if levels[k] == kinematics.WHOLE:
            read[3 + 4 * k : 7 + 4 * k] = True
    return read


@pytest.mark.parametrize("density", ["gaussian", "student-t"])
@pytest.mark.parametrize("partition", body_partitions(), ids=lambda p: p.name)
def test_stage_fk_reads_only_its_columns_and_keeps_the_bits(density, partition) -> None:
    skeleton, pl, code, chain, thetas, y = _setting(density, 51)
    summed = np.asarray(partition.points, dtype=np.int64)
    levels = kinematics.limb_levels(summed)
    fk = kinematics.forward_kinematics_some(skeleton, thetas, levels, chain=chain)
    want = points.point_log_g(fk, y, summed, pl.whitening, pl.log_norm, code, pl.dof)
    assert np.isfinite(want).all()
    poisoned = thetas.copy()
    poisoned[:, ~_read_columns(levels, with_trunk=True)] = np.nan
    got = np.empty(len(thetas))
    points._fk_log_g_kernel(
        poisoned, points.NO_TRUNK, points.COMPUTE_TRUNK, chain, levels, y, summed,
        pl.whitening, pl.log_norm, code, pl.dof, got,
    )  # fmt: skip
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("partition", LIMB_PARTITIONS, ids=lambda p: p.name)
def test_a_limb_stage_reading_carried_trunk_rotations_reads_no_trunk_column(partition) -> None:
    skeleton, pl, code, chain, thetas, y = _setting("gaussian", 52)
    trunk_stage = next(p for p in body_partitions() if 0 in p.dofs)
    trunk_points = np.asarray(trunk_stage.points, dtype=np.int64)
    kept = np.empty((len(thetas), 9))
    scratch = np.empty(len(thetas))
    points._fk_log_g_kernel(
        thetas, kept, points.KEEP_TRUNK, chain, kinematics.limb_levels(trunk_points), y,
        trunk_points, pl.whitening, pl.log_norm, code, pl.dof, scratch,
    )  # fmt: skip
    summed = np.asarray(partition.points, dtype=np.int64)
    levels = kinematics.limb_levels(summed)
    want = np.empty(len(thetas))
    points._fk_log_g_kernel(
        thetas, points.NO_TRUNK, points.COMPUTE_TRUNK, chain, levels, y, summed,
        pl.whitening, pl.log_norm, code, pl.dof, want,
    )  # fmt: skip
    poisoned = thetas.copy()
    poisoned[:, ~_read_columns(levels, with_trunk=False)] = np.nan  # the trunk's too
    got = np.empty(len(thetas))
    points._fk_log_g_kernel(
        poisoned, kept, points.READ_TRUNK, chain, levels, y, summed, pl.whitening,
        pl.log_norm, code, pl.dof, got,
    )  # fmt: skip
    np.testing.assert_array_equal(got, want)
    assert np.isfinite(got).all()


@pytest.mark.parametrize("partition", body_partitions(), ids=lambda p: p.name)
def test_the_stage_check_reads_only_its_joints_columns(partition) -> None:
    rng = np.random.default_rng(53)
    rom = limits.RangeOfMotion.healthy_adult()
    lower = np.ascontiguousarray(rom.anatomical_lower)
    upper = np.ascontiguousarray(rom.anatomical_upper)
    thetas = rng.normal(0.0, 0.9, (3000, N_DOF))
    flags = rom_kernels.joint_flags(partition.dofs)
    want = np.empty(len(thetas), dtype=np.int8)
    rom_kernels._anatomical_codes_some_kernel(thetas, lower, upper, flags, want)
    assert (want == rom_kernels.INSIDE).sum() > 100 and (want != rom_kernels.INSIDE).sum() > 100
    poisoned = np.full_like(thetas, np.nan)
    poisoned[:, partition.dofs] = thetas[:, partition.dofs]
    got = np.empty(len(thetas), dtype=np.int8)
    rom_kernels._anatomical_codes_some_kernel(poisoned, lower, upper, flags, got)
    np.testing.assert_array_equal(got, want)
    # and a NaN in a judged column is judged (outside), so the judged columns are read
    poisoned[:5, partition.dofs[0]] = np.nan
    rom_kernels._anatomical_codes_some_kernel(poisoned, lower, upper, flags, got)
    assert (got[:5] != rom_kernels.INSIDE).all()


def test_every_joint_flagged_is_the_whole_state_check() -> None:
    rng = np.random.default_rng(54)
    rom = limits.RangeOfMotion.healthy_adult()
    lower = np.ascontiguousarray(rom.anatomical_lower)
    upper = np.ascontiguousarray(rom.anatomical_upper)
    thetas = rng.normal(0.0, 0.5, (1000, N_DOF))
    got = np.empty(len(thetas), dtype=np.int8)
    want = np.empty(len(thetas), dtype=np.int8)
    flags = rom_kernels.joint_flags(np.arange(N_DOF))
    rom_kernels._anatomical_codes_some_kernel(thetas, lower, upper, flags, got)
    rom_kernels._anatomical_codes_kernel(thetas, lower, upper, want)
    np.testing.assert_array_equal(got, want)
    assert len(set(want.tolist())) >= 2
