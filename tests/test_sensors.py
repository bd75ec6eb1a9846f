"""The sensor suite (docs/conventions.md#sensors and docs/conventions.md#faults-and-disturbances):
noise, faults, camera frame rate and seeding."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ftaic.robots.planar2dof import Planar2DOF
from ftaic.sensors import DistortedCamera, ScheduledFault, SensorSuite
from ftaic.sensors.faults import FAULT_KINDS, SENSORS
from ftaic.sensors.noise import BLOCK_ROWS

ROBOT = Planar2DOF()
CAMERA = DistortedCamera(ROBOT)
DT = 1e-3
SIGMA_Q, SIGMA_DQ, SIGMA_V = 1e-3, 1e-3, 0.01  # docs/conventions.md#sensors
SEEDS = (11, 12, 13)
STEPS = 400
K_START, K_END = 120, 300
ATOL = 1e-12


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Nothing here should touch a cache, but never let it be ~/.cache."""
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path / "cache"))


def trajectory(steps: int, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth true state (q_k, q̇_k), (steps, B, 2), different for every trial."""
    t = DT * np.arange(steps)[:, None, None]
    phase = np.arange(batch)[None, :, None] * np.array([0.3, 0.7])
    q = np.array([-0.4, 0.6]) + 0.5 * np.sin(2.0 * t + phase)
    dq = 1.0 * np.cos(2.0 * t + phase)
    return q, dq


def make_suite(faults=(), camera_period: int = 1, camera=CAMERA) -> SensorSuite:
    return SensorSuite(
        robot=ROBOT,
        dt=DT,
        sigma_q=SIGMA_Q,
        sigma_dq=SIGMA_DQ,
        sigma_v=SIGMA_V,
        camera=camera,
        camera_period=camera_period,
        faults=tuple(faults),
    )


def run(suite: SensorSuite, seeds=SEEDS, steps: int = STEPS, trials=None) -> dict:
    """Read every step; returns {sensor: (steps, B, channels)} and the times."""
    q, dq = trajectory(steps, len(SEEDS))
    if trials is not None:
        q, dq = q[:, trials], dq[:, trials]
    sensors = suite.start(list(seeds))
    out: dict[str, list] = {"encoder": [], "velocity": [], "camera": [], "t": []}
    for k in range(steps):
        r = sensors.read(k, q[k], dq[k])
        out["encoder"].append(r.y_q)
        out["velocity"].append(r.y_dq)
        out["camera"].append(r.y_v)
        out["t"].append(r.t)
    return {key: np.asarray(v) for key, v in out.items()}


def clean_signals(steps: int = STEPS) -> dict:
    q, dq = trajectory(steps, len(SEEDS))
    return {"encoder": q, "velocity": dq, "camera": CAMERA.mean(q)}


def fault(sensor, kind, channels, **kw) -> ScheduledFault:
    return ScheduledFault(sensor, kind, tuple(channels), K_START, K_END, **kw)


PARAMS = {
    "freeze": {},
    "bias": {"value": 0.04},
    "drift": {"rate": 0.5},
    "gain": {"value": 1.3},
    "noise": {"sigma": 0.05},
    "dropout": {},
}


@pytest.fixture(scope="module")
def healthy() -> dict:
    return run(make_suite())


# -- the healthy reading -----------------------------------------------------------------------
def test_healthy_reading_is_truth_plus_noise(healthy):
    clean = clean_signals()
    np.testing.assert_allclose(healthy["t"], DT * np.arange(STEPS), rtol=0, atol=1e-15)
    for sensor, sigma in zip(SENSORS, (SIGMA_Q, SIGMA_DQ, SIGMA_V), strict=True):
        assert healthy[sensor].shape == (STEPS, len(SEEDS), 2)
        z = (healthy[sensor] - clean[sensor]) / sigma
        assert np.all(np.isfinite(z))
        assert abs(z.mean()) < 5 / np.sqrt(z.size)  # 2400 samples
        assert abs(z.std() - 1) < 0.1
    # independent noise on each sensor: the standardised noises are uncorrelated
    zs = [
        ((healthy[s] - clean[s]) / sig).ravel()
        for s, sig in zip(SENSORS, (SIGMA_Q, SIGMA_DQ, SIGMA_V), strict=True)
    ]
    corr = np.corrcoef(zs)
    assert np.max(np.abs(corr - np.eye(3))) < 0.1


# -- each fault kind: only its sensor, its channels, its steps ---------------------------------
@pytest.mark.parametrize(
    ("sensor", "kind", "channels"),
    [(s, k, (1,)) for s, k in itertools.product(SENSORS, FAULT_KINDS)]
    + [(s, k, (0,)) for s, k in itertools.product(SENSORS, ("freeze", "bias"))]
    + [(s, k, (0, 1)) for s, k in itertools.product(SENSORS, FAULT_KINDS)],
)
def test_fault_acts_only_on_its_channels_and_window(healthy, sensor, kind, channels):
    f = fault(sensor, kind, channels, **PARAMS[kind])
    faulty = run(make_suite([f]))
    clean = clean_signals()
    active = np.zeros(STEPS, dtype=bool)
    active[K_START:K_END] = True
    ch = list(channels)
    others = [c for c in range(2) if c not in channels]

    # untouched: other sensors always, this sensor's other channels always, its steps outside
    for s in SENSORS:
        if s != sensor:
            np.testing.assert_array_equal(faulty[s], healthy[s])
    np.testing.assert_array_equal(faulty[sensor][..., others], healthy[sensor][..., others])
    np.testing.assert_array_equal(faulty[sensor][~active], healthy[sensor][~active])

    y = faulty[sensor][active][..., ch]  # (K_END - K_START, B, len(ch))
    y_ok = healthy[sensor][active][..., ch]
    k = np.arange(K_START, K_END)[:, None, None]
    if kind == "freeze":  # the noisy value it had at k_start
        np.testing.assert_array_equal(
            y, np.broadcast_to(healthy[sensor][K_START][..., ch], y.shape)
        )
    elif kind == "bias":
        np.testing.assert_allclose(y - y_ok, PARAMS[kind]["value"], rtol=0, atol=ATOL)
    elif kind == "drift":
        np.testing.assert_allclose(
            y - y_ok,
            np.broadcast_to(PARAMS[kind]["rate"] * (k - K_START) * DT, y.shape),
            rtol=0,
            atol=ATOL,
        )
    elif kind == "gain":  # multiplies the clean signal; the noise stays as it was
        c = clean[sensor][active][..., ch]
        np.testing.assert_allclose(y, PARAMS[kind]["value"] * c + (y_ok - c), rtol=0, atol=ATOL)
        assert np.max(np.abs(y - y_ok)) > 0.1 * np.max(np.abs(c))
    elif kind == "noise":
        extra = (y - y_ok) / PARAMS[kind]["sigma"]
        assert np.all(extra != 0)
        assert abs(extra.mean()) < 5 / np.sqrt(extra.size)
        assert abs(extra.std() - 1) < 0.2
        # independent of the sensor's own noise
        own = (y_ok - clean[sensor][active][..., ch]).ravel()
        assert abs(np.corrcoef(extra.ravel(), own)[0, 1]) < 0.25
    elif kind == "dropout":
        assert np.all(np.isnan(y))
    else:  # pragma: no cover
        raise AssertionError(kind)
    # the fault ends at k_end: the reading is finite and healthy again
    assert np.all(np.isfinite(faulty[sensor][K_END:]))


def test_freeze_holds_the_noisy_value_not_the_clean_one(healthy):
    faulty = run(make_suite([fault("encoder", "freeze", (0,))]))
    held = faulty["encoder"][K_START:K_END, :, 0]
    assert np.all(held == healthy["encoder"][K_START, :, 0])
    assert np.all(held != clean_signals()["encoder"][K_START, :, 0])
    # the arm keeps moving while the channel is frozen
    assert np.all(np.abs(healthy["encoder"][K_END - 1, :, 0] - held[0]) > 10 * SIGMA_Q)


def test_fault_at_step_zero_and_until_the_end():
    f = ScheduledFault("camera", "bias", (0, 1), 0, STEPS, value=-0.04)
    faulty = run(make_suite([f]))
    healthy = run(make_suite())
    np.testing.assert_allclose(faulty["camera"] - healthy["camera"], -0.04, rtol=0, atol=ATOL)


def test_overlapping_faults_apply_in_order(healthy):
    """Bias then gain: the gain acts on the clean signal, the bias stays additive."""
    faults = [
        fault("encoder", "bias", (0,), value=0.1),
        fault("encoder", "gain", (0,), value=2.0),
        ScheduledFault("encoder", "dropout", (1,), K_START + 50, K_START + 60),
    ]
    faulty = run(make_suite(faults))
    clean = clean_signals()["encoder"]
    sl = slice(K_START, K_END)
    np.testing.assert_allclose(
        faulty["encoder"][sl, :, 0],
        healthy["encoder"][sl, :, 0] + 0.1 + clean[sl, :, 0],
        rtol=0,
        atol=ATOL,
    )
    assert np.all(np.isnan(faulty["encoder"][K_START + 50 : K_START + 60, :, 1]))
    assert np.all(np.isfinite(faulty["encoder"][K_START + 60 :, :, 1]))


def test_freeze_then_bias_on_the_held_value(healthy):
    faults = [fault("velocity", "freeze", (1,)), fault("velocity", "bias", (1,), value=0.5)]
    faulty = run(make_suite(faults))
    np.testing.assert_allclose(
        faulty["velocity"][K_START:K_END, :, 1],
        np.broadcast_to(healthy["velocity"][K_START, :, 1] + 0.5, (K_END - K_START, len(SEEDS))),
        rtol=0,
        atol=ATOL,
    )


# -- camera frame rate -----------------------------------------------------------------------
@pytest.mark.parametrize("period", [2, 3, 33])
def test_camera_period_gives_nan_between_frames(healthy, period):
    slow = run(make_suite(camera_period=period))
    frame = np.arange(STEPS) % period == 0
    assert np.all(np.isnan(slow["camera"][~frame]))
    assert np.all(np.isfinite(slow["camera"][frame]))
    # frames are the every-step camera's readings; encoders and velocities are unaffected
    np.testing.assert_array_equal(slow["camera"][frame], healthy["camera"][frame])
    np.testing.assert_array_equal(slow["encoder"], healthy["encoder"])
    np.testing.assert_array_equal(slow["velocity"], healthy["velocity"])


def test_camera_every_step_never_nan(healthy):
    assert np.all(np.isfinite(healthy["camera"]))


def test_camera_disabled_reads_nan(healthy):
    off = run(make_suite(camera=None))
    assert np.all(np.isnan(off["camera"]))
    assert off["camera"].shape == healthy["camera"].shape
    np.testing.assert_array_equal(off["encoder"], healthy["encoder"])
    np.testing.assert_array_equal(off["velocity"], healthy["velocity"])


def test_reading_stacked_order():
    q, dq = trajectory(1, 3)
    r = make_suite().start(list(SEEDS)).read(0, q[0], dq[0])
    st = r.stacked()
    assert st.shape == (3, 6)
    np.testing.assert_array_equal(st, np.concatenate([r.y_q, r.y_dq, r.y_v], axis=-1))


# -- seeding ------------------------------------------------------------------------------------
ALL_FAULTS = [
    fault("encoder", "freeze", (0,)),
    fault("encoder", "noise", (1,), sigma=0.01),
    fault("velocity", "drift", (0, 1), rate=0.2),
    fault("camera", "noise", (0, 1), sigma=0.02),
    fault("camera", "gain", (1,), value=0.9),
    ScheduledFault("velocity", "dropout", (1,), 10, 20),
]
LONG = BLOCK_ROWS + 100  # crosses a noise-block refill


def test_same_seeds_bit_identical():
    suite = make_suite(ALL_FAULTS, camera_period=2)
    a = run(suite, steps=LONG)
    b = run(suite, steps=LONG)
    for s in SENSORS:
        np.testing.assert_array_equal(a[s], b[s])  # NaNs compare equal here
    c = run(suite, seeds=(21, 22, 23), steps=LONG)
    for s in SENSORS:
        assert not np.array_equal(a[s], c[s], equal_nan=True)


def test_trial_of_batch_equals_seed_alone():
    suite = make_suite(ALL_FAULTS, camera_period=3)
    batch = run(suite, steps=LONG)
    for i, seed in enumerate(SEEDS):
        alone = run(suite, seeds=(seed,), steps=LONG, trials=[i])
        for s in SENSORS:
            np.testing.assert_array_equal(alone[s][:, 0], batch[s][:, i])
    # order does not matter either
    rev = run(suite, seeds=SEEDS[::-1], steps=LONG, trials=[2, 1, 0])
    for s in SENSORS:
        np.testing.assert_array_equal(rev[s][:, ::-1], batch[s])


def test_seed_sequences_are_not_consumed():
    """A SeedSequence seed behaves like its integer and can be reused (no hidden state)."""
    suite = make_suite(ALL_FAULTS)
    as_int = run(suite, steps=300)
    sequences = [np.random.SeedSequence(s) for s in SEEDS]
    first = run(suite, seeds=sequences, steps=300)
    again = run(suite, seeds=sequences, steps=300)  # same objects a second time
    for s in SENSORS:
        np.testing.assert_array_equal(first[s], as_int[s])
        np.testing.assert_array_equal(again[s], first[s])
    # spawned children (a campaign's trials) are distinct and reproducible
    kids = np.random.SeedSequence(99).spawn(3)
    kids_again = np.random.SeedSequence(99).spawn(3)
    a = run(suite, seeds=kids, steps=50)
    b = run(suite, seeds=kids_again, steps=50)
    np.testing.assert_array_equal(a["encoder"], b["encoder"])
    assert not np.array_equal(a["encoder"][:, 0], a["encoder"][:, 1])


def test_noise_fault_does_not_change_the_sensor_noise(healthy):
    """Adding a fault (even one that draws extra noise) leaves the other channels' noise alone."""
    faulty = run(make_suite([fault("camera", "noise", (0,), sigma=0.1)]))
    np.testing.assert_array_equal(faulty["encoder"], healthy["encoder"])
    np.testing.assert_array_equal(faulty["camera"][..., 1], healthy["camera"][..., 1])


def test_noise_faults_on_different_sensors_are_independent(healthy):
    """Each sensor's extra noise comes from its own columns of the fault-noise stream."""
    faults = [fault(s, "noise", (0, 1), sigma=0.05) for s in SENSORS]
    faulty = run(make_suite(faults))
    sl = slice(K_START, K_END)
    extra = [((faulty[s] - healthy[s])[sl] / 0.05).reshape(-1) for s in SENSORS]
    corr = np.corrcoef(extra)
    assert np.max(np.abs(corr - np.eye(3))) < 0.2  # 1080 samples each
    for e in extra:
        assert abs(e.std() - 1) < 0.1
