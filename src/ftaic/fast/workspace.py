"""A trial's scratch buffers, by role, allocated once per trial (the hot loop allocates none).

Each role's buffers are a ``NamedTuple`` so a function's signature says which scratch it may
write. Shapes: n joints, m camera coordinates, D = 2n + m stacked channels, N GP training
points, L = 2n the UKF's state, S = 2L + 1 sigma points.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ftaic.diagnosis.decision import DecisionWork
from ftaic.fast.aba import SPATIAL_ROWS
from ftaic.fast.chain import VECTORS

BODY = np.dtype(
    [
        ("R", "f8", (3, 3)),  # pose in the parent at q
        ("p", "f8", (3,)),
        ("w", "f8", (3,)),  # spatial velocity: angular, linear
        ("v", "f8", (3,)),
        ("alpha", "f8", (3,)),  # spatial acceleration
        ("acc", "f8", (3,)),
        ("force", "f8", (3,)),  # spatial force: linear, moment
        ("torque", "f8", (3,)),
        ("oR", "f8", (3, 3)),  # pose in the world
        ("op", "f8", (3,)),
        ("IA", "f8", (6, 6)),  # the ABA's articulated inertia (ftaic.fast.aba)
        ("spatial", "f8", (SPATIAL_ROWS, 6)),  # its 6-vectors (rows named there)
        ("D", "f8"),  # S_i^T U_i + armature
        ("u", "f8"),  # tau_i - S_i^T p^A_i
        ("scratch", "f8", (6, 3, 3)),  # blocks of X^T I X
    ]
)
"""One body's quantities in the chain's recursions (a structured record)."""


class ChainWork(NamedTuple):
    """The chain's recursions: per body its :data:`BODY` record (the ABA's buffers
    included: a record, not more arrays, because numba passes every array of a tuple as
    several arguments to each function that takes it), M, its Cholesky factor L, and the
    length-n work vectors (rows named in :mod:`ftaic.fast.chain`)."""

    bodies: np.ndarray  # (n,) BODY
    M: np.ndarray
    L: np.ndarray
    vectors: np.ndarray  # (VECTORS, n)


class SensorWork(NamedTuple):
    """The clean signal and the reading [y_q, y_q̇, y_v] (D,), the camera map's p and J."""

    clean: np.ndarray
    y: np.ndarray
    g: np.ndarray
    J: np.ndarray


class InnovationWork(NamedTuple):
    """The controlling estimator's prediction x̂ (2n), g_v and J_v at its starting belief,
    its sensory prediction errors ε (D), which channels are present, and the residual r_k
    (NaN where missing)."""

    x_hat: np.ndarray
    g: np.ndarray
    J: np.ndarray
    eps: np.ndarray
    present: np.ndarray
    residual: np.ndarray


class BeliefWork(NamedTuple):
    """The belief descent's scratch: the next belief, and g_v, J_v, ε at the current one."""

    new: np.ndarray
    g: np.ndarray
    J: np.ndarray
    eps: np.ndarray
    present: np.ndarray


class IsolationWork(NamedTuple):
    """F_p's and F_v's innovations (F_p's g_v and J_v stay zero: it has no camera)."""

    p: InnovationWork
    v: InnovationWork


class TestWork(NamedTuple):
    """One residual test's scratch: its channels' residual, presence, the indices present,
    the covariance of those and its Cholesky factor, the whitened residual and the z-scores."""

    r: np.ndarray
    present: np.ndarray
    idx: np.ndarray
    C: np.ndarray
    L: np.ndarray
    zz: np.ndarray
    z: np.ndarray


class ActionWork(NamedTuple):
    """The new action, f*, the applied torque, the action prior's u_ff, and the AIC's
    gradients."""

    u_new: np.ndarray
    f_star: np.ndarray
    u_applied: np.ndarray
    u_ff: np.ndarray
    d_mu: np.ndarray
    d_mu_p: np.ndarray
    du: np.ndarray
    eps_mu_p: np.ndarray
    ones: np.ndarray


class FreeEnergyWork(NamedTuple):
    """g_v and the sensory errors at the updated belief, where F is evaluated."""

    g: np.ndarray
    J: np.ndarray
    eps: np.ndarray
    present: np.ndarray


class UKFWork(NamedTuple):
    """The UKF's sigma points X, their images Y (dynamics) and Z (measurement), the
    Cholesky factor of (L + λ)P, the innovation ν, the per-block NIS and dof, the rows used,
    the isolation z-scores, and the correction's scratch (ftaic.fast.ukf.ukf_correct_into)."""

    X: np.ndarray
    Y: np.ndarray
    L_x: np.ndarray
    Z: np.ndarray
    nu: np.ndarray
    block_nis: np.ndarray
    block_dof: np.ndarray
    used: np.ndarray
    z_iso: np.ndarray
    idx: np.ndarray
    zhat: np.ndarray
    S: np.ndarray
    L_S: np.ndarray
    Pxz: np.ndarray
    K: np.ndarray
    KS: np.ndarray
    v: np.ndarray


class Workspace(NamedTuple):
    """All of a trial's scratch; ``gp_k`` holds the GP's kernel values (N,)."""

    gp_k: np.ndarray
    chain: ChainWork
    sensor: SensorWork
    innov: InnovationWork
    belief: BeliefWork
    iso: IsolationWork
    test: TestWork
    decision: DecisionWork
    action: ActionWork
    fe: FreeEnergyWork
    ukf: UKFWork


@njit(cache=True)
def chain_work(n):
    """Scratch of a chain of n joints (n = 0 for the planar arm: unused)."""
    bodies = np.zeros(n, dtype=BODY)
    return ChainWork(bodies, np.empty((n, n)), np.empty((n, n)), np.zeros((VECTORS, n)))


@njit(cache=True)
def ukf_work(n, D):
    """Scratch of the UKF baseline for 2n states and D measurement rows."""
    L = 2 * n
    S = 2 * L + 1
    return UKFWork(
        X=np.empty((S, L)),
        Y=np.empty((S, L)),
        L_x=np.empty((L, L)),
        Z=np.zeros((S, D)),
        nu=np.empty(D),
        block_nis=np.empty(3),
        block_dof=np.empty(3, dtype=np.int64),
        used=np.empty(D, dtype=np.bool_),
        z_iso=np.zeros(D),
        idx=np.zeros(D, dtype=np.int64),
        zhat=np.zeros(D),
        S=np.zeros((D, D)),
        L_S=np.zeros((D, D)),
        Pxz=np.zeros((L, D)),
        K=np.zeros((L, D)),
        KS=np.zeros((L, D)),
        v=np.zeros(D),
    )


@njit(cache=True)
def _errors_work(n, m):
    """(g (m,), J (m, n), ε (D,), present (D,)) for an evaluation of the sensory errors."""
    D = 2 * n + m
    return np.empty(m), np.empty((m, n)), np.empty(D), np.empty(D, dtype=np.bool_)


@njit(cache=True)
def _innovation_work(n, m, zero_camera):
    """An estimator's innovation buffers; ``zero_camera``: g_v and J_v zero (F_p)."""
    D = 2 * n + m
    g = np.zeros(m) if zero_camera else np.empty(m)
    J = np.zeros((m, n)) if zero_camera else np.empty((m, n))
    return InnovationWork(
        np.empty(2 * n), g, J, np.empty(D), np.empty(D, dtype=np.bool_), np.empty(D)
    )


@njit(cache=True)
def make_workspace(n, m, N, chain_joints):
    """Every buffer of one trial (``chain_joints``: n for a chain, 0 for the planar arm)."""
    D = 2 * n + m
    innov = _innovation_work(n, m, False)
    belief = BeliefWork(np.empty(2 * n), *_errors_work(n, m))
    iso = IsolationWork(_innovation_work(n, m, True), _innovation_work(n, m, False))
    test = TestWork(
        r=np.empty(D),
        present=np.empty(D, dtype=np.bool_),
        idx=np.empty(D, np.int64),
        C=np.empty((D, D)),
        L=np.zeros((D, D)),
        zz=np.empty(D),
        z=np.empty(D),
    )
    z3, b3 = np.zeros(3), np.zeros(3, dtype=np.bool_)
    decision = DecisionWork(np.zeros((3, D)), z3, z3.copy(), z3.copy(), b3, b3.copy(), z3.copy())
    vec = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    action = ActionWork(*vec, np.empty(n), np.empty(n), np.ones(2 * n, dtype=np.bool_))
    sensor = SensorWork(np.empty(D), np.empty(D), np.empty(m), np.empty((m, n)))
    fe = FreeEnergyWork(*_errors_work(n, m))
    return Workspace(
        np.empty(N),
        chain_work(chain_joints),
        sensor,
        innov,
        belief,
        iso,
        test,
        decision,
        action,
        fe,
        ukf_work(n, D),
    )
