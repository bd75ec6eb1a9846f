"""The sensors: :meth:`SensorSuite.start(seeds).read(k, q, dq)` against
:func:`ftaic.fast.sensors.read_sensors_into`, over a sequence of steps with random true
states and every fault kind (the faults themselves are the shared
:func:`ftaic.sensors.injection.inject_faults_into`; what is compared is the reading around
them: the noise, the camera map, the freeze memory across steps, missing frames). Both read
the same seeds: the reference its BatchNormalStream, the compiled path the rows the driver
draws (:func:`ftaic.fast.driver._blocks`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.fast.driver import _blocks
from ftaic.fast.layouts import PlantState
from ftaic.fast.pack import pack_sensors
from ftaic.fast.sensors import read_sensors_into
from ftaic.fast.workspace import SensorWork
from ftaic.seeds import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM, child_seed
from ftaic.sensors import DistortedCamera, ScheduledFault, SensorSuite
from ftaic.sensors.injection import fault_table, freeze_memory
from ftaic.vocabulary import FAULT_KINDS, SENSORS

from .helpers import angles, check, distortion, examples, floats, planar, velocities

#: the noise rows and the fault arithmetic are identical; the camera's forward kinematics
#: is NumPy's cos/sin against libm's (an ulp of a ~2 m reading): 1e-12
READING_TOL = 1e-12
DT = 1e-3


@st.composite
def faults(draw, steps: int, n: int, m: int, kind: str | None = None):
    """A ScheduledFault (of ``kind``, else any) active over part of the ``steps``."""
    kind = kind or draw(st.sampled_from(FAULT_KINDS))
    sensor = draw(st.sampled_from(SENSORS))
    width = m if sensor == "camera" else n
    channels = draw(st.lists(st.integers(0, width - 1), min_size=1, max_size=width, unique=True))
    k_start = draw(st.integers(0, steps - 1))
    k_end = draw(st.integers(k_start, steps + 1))
    value = draw(floats(0.0, 2.0) if kind == "gain" else floats(-0.5, 0.5))
    return ScheduledFault(sensor, kind, tuple(sorted(channels)), k_start, k_end, value=value,
                          rate=draw(floats(-5.0, 5.0)), sigma=draw(floats(0.0, 0.1)))  # fmt: skip


@pytest.mark.parametrize("kind", FAULT_KINDS)
@examples(25)
@given(data=st.data(), seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 12),
       camera_on=st.booleans(), period=st.integers(1, 3),
       sigmas=st.tuples(floats(0.0, 0.01), floats(0.0, 0.01), floats(0.0, 0.05)))  # fmt: skip
def test_sensor_readings(kind, data, seed, steps, camera_on, period, sigmas):
    """Two trials (seeds ``seed``, ``seed + 1``), ``steps`` steps of random (q, q̇): each
    step's reading [y_q, y_q̇, y_v] of the reference suite ↔ read_sensors_into, with a fault
    of ``kind`` and up to two more of any kind, overlapping in any order."""
    robot, model, work = planar()
    n, m = robot.n, robot.task_dim
    D = 2 * n + m
    scheduled = [data.draw(faults(steps, n, m, kind), label="fault")]
    scheduled += data.draw(st.lists(faults(steps, n, m), max_size=2), label="more faults")
    dist = distortion()
    camera = DistortedCamera(robot, dist) if camera_on else None
    suite = SensorSuite(robot, DT, *sigmas, camera, period, tuple(scheduled))
    seeds = [seed, seed + 1]
    run = suite.start(seeds)

    sensors, table = pack_sensors(suite, dist), fault_table(suite.faults, n, m)
    noisy = any(f.kind == "noise" for f in suite.faults)
    trials = []
    for sd in seeds:
        z = _blocks(np.random.default_rng(child_seed(sd, SENSOR_NOISE_STREAM)), steps, D)
        extra = _blocks(np.random.default_rng(child_seed(sd, FAULT_NOISE_STREAM)), steps, D)
        held, held_set = freeze_memory(table)
        plant = PlantState(np.zeros(n), np.zeros(n), held, held_set)
        sw = SensorWork(np.empty(D), np.empty(D), np.empty(m), np.empty((m, n)))
        trials.append((z, extra if noisy else np.zeros((steps, D)), plant, sw))

    for k in range(steps):
        q = np.stack([data.draw(angles(n), label=f"q[{k}]") for _ in seeds])
        dq = np.stack([data.draw(velocities(n), label=f"dq[{k}]") for _ in seeds])
        ref = run.read(k, q, dq).stacked()
        assert ref.shape == (len(seeds), D)
        for b, (z, extra, plant, sw) in enumerate(trials):
            plant.q[:], plant.dq[:] = q[b], dq[b]
            read_sensors_into(sensors, table, model, work, DT, plant, k, z[k], extra[k], sw)
            check(f"SensorRun.read ↔ read_sensors_into [{kind}]", ref[b], sw.y, READING_TOL)
