"""Campaign files and the trial sampler: the shipped campaigns load; trial i depends only on
(campaign seed, i); every sampled trial builds a valid scenario for every variant; fault and
goal times respect the run and each other; the distributions are as specified; calibration
trials never share a seed with a trial; every malformed campaign is one line naming the key."""

from __future__ import annotations

import copy
import tomllib
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from ftaic.campaign.sampling import (
    Trial,
    calibration_trial,
    sample_trial,
    sample_trials,
    trial_rng,
    trial_scenario,
)
from ftaic.campaign.spec import Campaign, campaign_from_dict, load_campaign
from ftaic.errors import ConfigError

from .conftest import ROOT, SCENARIOS

CAMPAIGNS = ROOT / "campaigns"
PAPER_MC = CAMPAIGNS / "paper_mc.toml"
QUICK = CAMPAIGNS / "quick.toml"
VARIANTS = [
    "aic_static",
    "aic_static_norec",
    "uaic_cheb",
    "uaic_cheb_norec",
    "uaic_dyn",
    "uaic_dyn_norec",
    "uaic_dyn_rl",
    "uaic_dyn_seq",
    "uaic_dyn_seq_dist",
    "ukf_nis",
    "ukf_nis_norec",
]


@pytest.fixture(scope="module")
def paper() -> Campaign:
    return load_campaign(PAPER_MC)


@pytest.fixture(scope="module")
def trials(paper: Campaign) -> list[Trial]:
    return [sample_trial(paper, i) for i in range(400)]


def _data() -> dict[str, Any]:
    data = tomllib.loads(PAPER_MC.read_text(encoding="utf-8"))
    data["base"] = str(SCENARIOS / "paper_healthy.toml")
    return data


# -- the shipped campaigns -------------------------------------------------------------


def test_paper_mc_loads(paper: Campaign):
    assert paper.name == "paper_mc"
    assert paper.base_path.resolve() == (SCENARIOS / "paper_healthy.toml").resolve()
    assert paper.trials.count == 1400
    assert paper.n_healthy == 350
    assert paper.run_duration == 20.0
    assert [v.name for v in paper.variants] == VARIANTS
    assert paper.targets.low == [-1.2, -1.2] and paper.targets.high == [1.2, 1.2]
    assert paper.targets.changes == [1, 3]
    assert set(paper.faults.kinds) == {"freeze", "bias", "drift", "gain", "noise", "dropout"}
    assert set(paper.faults.sensors) == {"encoder", "velocity", "camera"}


def test_paper_mc_variants_are_what_their_names_say(paper: Campaign):
    s = {name: paper.variant_scenario(name) for name in VARIANTS}
    for name in VARIANTS:
        assert s[name].fdi.enabled
        assert s[name].fdi.recovery == ("none" if name.endswith("_norec") else "channel")
        assert paper.variant(name).kind == ("ukf" if name.startswith("ukf") else "scenario")
    for name in ("aic_static", "aic_static_norec"):
        assert s[name].controller.type == "aic"
        assert s[name].fdi.method == "static_spe"
        assert s[name].controller.precision.camera == 0.2  # as scenarios/aic_goal_changes.toml
        assert paper.variant(name).static_thresholds == "healthy_max"
    for name in ("uaic_cheb", "uaic_cheb_norec", "uaic_dyn", "uaic_dyn_norec", "uaic_dyn_rl"):
        assert s[name].controller.type == "uaic"
        assert s[name].fdi.method == "chebyshev"
        assert s[name].fdi.moments == "static"
        assert s[name].fdi.alpha == 0.05
        dyn = name.startswith("uaic_dyn")
        assert s[name].controller.prediction == ("dynamics" if dyn else "constant_velocity")
        assert s[name].fdi.run_level == ("max" if name.endswith("_rl") else "none")
        assert s[name].fdi.detector == "per_step"
    seq = s["uaic_dyn_seq"]
    assert seq.fdi.detector == "sequential" and seq.controller.prediction == "dynamics"
    assert seq.fdi.moments == "static"
    assert not seq.fdi.disturbance.enabled
    dist = s["uaic_dyn_seq_dist"]
    assert dist.fdi.disturbance.enabled and dist.fdi.detector == "sequential"
    assert dist.model_dump(exclude={"fdi"}) == seq.model_dump(exclude={"fdi"})
    assert paper.variant("aic_static").title == "AIC + static εᵀPε threshold"


def test_quick_is_paper_mc_with_40_trials(paper: Campaign):
    quick = load_campaign(QUICK)
    assert quick.trials.count == 40
    assert quick.n_healthy == 10
    a, b = quick.model_dump(), paper.model_dump()
    for d in (a, b):
        d.pop("name"), d.pop("description"), d["trials"].pop("count")
    assert a == b
    for i in (0, 7, 39):
        assert sample_trial(quick, i) == sample_trial(paper, i)


def test_to_toml_round_trips(paper: Campaign, tmp_path: Path):
    data = tomllib.loads(paper.to_toml())
    data["base"] = str(paper.base_path.resolve())
    again = campaign_from_dict(data, source="again")
    assert again.model_dump() == {**paper.model_dump(), "base": data["base"]}


# -- determinism -----------------------------------------------------------------------


def test_trial_is_a_function_of_seed_and_index_only(paper: Campaign):
    t7 = sample_trial(paper, 7)
    assert sample_trial(paper, 7) == t7
    assert sample_trial(paper.with_trials(40), 7) == t7
    assert sample_trial(paper.with_trials(200), 7) == t7
    assert sample_trials(paper.with_trials(40))[7] == t7
    assert sample_trial(paper, 8) != t7
    other = paper.model_copy(update={"seed": paper.seed + 1})
    assert sample_trial(other, 7).seed != t7.seed
    # the trial generator is the documented one
    a, b = trial_rng(paper.seed, 7), trial_rng(paper.seed, 7)
    assert a.random() == b.random()


def test_healthy_trials_draw_goals_and_disturbances_the_same_way(paper: Campaign):
    # trial 7 is healthy with healthy_every = 4, faulty with healthy_every = 0
    none_healthy = paper.model_copy(
        update={"trials": paper.trials.model_copy(update={"healthy_every": 0})}
    )
    healthy, faulty = sample_trial(paper, 7), sample_trial(none_healthy, 7)
    assert healthy.healthy and healthy.fault is None and healthy.moving is None
    assert not faulty.healthy and faulty.fault is not None
    assert healthy.targets == faulty.targets
    assert healthy.disturbances == faulty.disturbances
    assert healthy.seed == faulty.seed
    # and the fault of a faulty trial does not depend on healthy_every
    assert sample_trial(none_healthy, 6) == sample_trial(paper, 6)


def test_with_trials_rejects_a_bad_count(paper: Campaign):
    with pytest.raises(ConfigError, match="--trials"):
        paper.with_trials(0)
    assert paper.with_trials(5).trials.count == 5
    assert paper.trials.count == 1400


# -- healthy pattern -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("every", "count", "healthy"),
    [(4, 1400, 350), (4, 40, 10), (0, 50, 0), (1, 30, 30), (3, 10, 3)],
)
def test_healthy_every_pattern(paper: Campaign, every: int, count: int, healthy: int):
    c = paper.model_copy(
        update={"trials": paper.trials.model_copy(update={"healthy_every": every, "count": count})}
    )
    assert c.n_healthy == healthy
    flags = [sample_trial(c, i).healthy for i in range(min(count, 24))]
    assert flags == [every > 0 and i % every == every - 1 for i in range(len(flags))]


def test_paper_mc_healthy_trials_have_no_fault(trials: list[Trial]):
    for t in trials:
        assert t.healthy == (t.index % 4 == 3)
        assert (t.fault is None) == t.healthy
        assert (t.moving is None) == t.healthy  # onset = "moving_or_rest": faulty → a bool


# -- scenarios -------------------------------------------------------------------------


def test_every_trial_builds_a_valid_scenario_for_every_variant(
    paper: Campaign, trials: list[Trial]
):
    for t in trials[:300]:
        for name in VARIANTS:
            s = trial_scenario(paper, name, t)
            assert s.simulation.seed == t.seed  # paired: the same noise for every variant
            assert s.simulation.duration == paper.run_duration
            assert [(g.t, tuple(g.q)) for g in s.targets] == list(t.targets)
            assert len(s.faults) == (0 if t.fault is None else 1)
            assert len(s.disturbances) == len(t.disturbances)
            assert s.name == f"paper_mc-{name}-trial{t.index:05d}"
    t = trials[0]
    s = trial_scenario(paper, paper.variant("uaic_dyn"), t)
    assert t.fault is not None
    fault = s.faults[0]
    assert fault.sensor == t.fault["sensor"] and fault.kind == t.fault["kind"]
    assert fault.t_start == t.fault["t_start"] and fault.t_end == t.fault["t_end"]
    assert fault.channels == t.fault["channels"]
    assert s.controller.prediction == "dynamics"


def test_overrides_are_a_fresh_copy(trials: list[Trial]):
    t = next(t for t in trials if t.fault is not None)
    o = t.overrides()
    o["faults"][0]["sensor"] = "x"
    o["targets"][0]["q"][0] = 99.0
    assert t.fault is not None and t.fault["sensor"] != "x"
    assert t.targets[0][1][0] != 99.0
    assert set(o) == {"simulation", "targets", "faults", "disturbances"}
    assert set(o["simulation"]) == {"seed", "duration"}


# -- times -----------------------------------------------------------------------------


def test_goal_times_and_positions(paper: Campaign, trials: list[Trial]):
    T, gap = paper.run_duration, paper.targets.min_gap
    counts: Counter[int] = Counter()
    for t in trials:
        times = [g[0] for g in t.targets]
        assert times[0] == 0.0
        assert 1 <= len(times) - 1 <= 3
        counts[len(times) - 1] += 1
        assert all(b - a >= gap - 1e-9 for a, b in zip(times, times[1:], strict=False))
        assert times[-1] <= T - gap + 1e-9
        for _, q in t.targets:
            assert len(q) == 2 and all(-1.2 <= x <= 1.2 for x in q)
    assert set(counts) == {1, 2, 3}
    assert all(abs(n / len(trials) - 1 / 3) < 0.1 for n in counts.values())


def test_fault_times_are_within_the_run(paper: Campaign, trials: list[Trial]):
    T, f = paper.run_duration, paper.faults
    for t in trials:
        if t.fault is None:
            continue
        t0, t1 = t.fault["t_start"], t.fault["t_end"]
        assert 1.0 <= t0 < T
        assert t1 is None or t0 < t1 <= T
        if t1 is not None:
            assert t1 - t0 <= f.duration[1] + 1e-9
            assert t1 - t0 >= f.duration[0] - 1e-9 or t1 == T
        changes = [g[0] for g in t.targets]
        last = max(c for c in changes if c <= t0)
        nxt = min([c for c in changes if c > t0] + [T])
        if t.moving:
            assert f.moving_delay[0] - 1e-9 <= t0 - last <= f.moving_delay[1] + 1e-9
            assert last > 0  # after a goal change, not after the start
        else:
            assert t0 - last >= f.rest_after - 1e-9
            assert nxt - t0 >= f.rest_margin - 1e-9
    for t in trials:
        for d in t.disturbances:
            assert d["kind"] == "block"
            assert 0 <= d["t_start"] and d["t_start"] + d["duration"] <= T + 1e-9
            assert 0.2 <= d["duration"] <= 1.0


def test_explicit_onset_range(paper: Campaign):
    data = _data()
    data["faults"]["onset"] = [5.0, 6.0]
    c = campaign_from_dict(data, source="explicit")
    faulty = [t for t in (sample_trial(c, i) for i in range(60)) if t.fault is not None]
    assert faulty
    for t in faulty:
        assert 5.0 <= t.fault["t_start"] <= 6.0  # type: ignore[index]
        assert t.moving is None


# -- distributions ---------------------------------------------------------------------


def test_distributions_are_as_specified(paper: Campaign, trials: list[Trial]):
    faulty = [t for t in trials if t.fault is not None]
    assert len(faulty) == 300
    faults = [t.fault for t in faulty]
    assert faults and all(f is not None for f in faults)
    moving = sum(bool(t.moving) for t in faulty) / len(faulty)
    assert abs(moving - paper.faults.moving_fraction) <= 0.1
    permanent = sum(f["t_end"] is None for f in faults) / len(faults)  # type: ignore[index]
    assert abs(permanent - paper.faults.permanent_fraction) <= 0.1
    kinds = Counter(f["kind"] for f in faults)  # type: ignore[index]
    sensors = Counter(f["sensor"] for f in faults)  # type: ignore[index]
    assert set(kinds) == set(paper.faults.kinds)
    assert set(sensors) == set(paper.faults.sensors)
    assert all(n >= 25 for n in kinds.values())  # 300 / 6 = 50 expected
    assert all(n >= 60 for n in sensors.values())  # 300 / 3 = 100 expected
    all_channels = sum(f["channels"] == [0, 1] for f in faults) / len(faults)  # type: ignore[index]
    assert abs(all_channels - 0.5) <= 0.1
    assert all(f["channels"] in ([0], [1], [0, 1]) for f in faults)  # type: ignore[index]
    blocks = sum(bool(t.disturbances) for t in trials) / len(trials)
    assert abs(blocks - paper.disturbances.block_probability) <= 0.05
    signs: Counter[bool] = Counter()
    for f in faults:
        assert f is not None
        param = {"bias": "value", "drift": "rate", "gain": "value", "noise": "sigma"}.get(f["kind"])
        if param is None:
            assert not {"value", "rate", "sigma"} & set(f)
            continue
        lo, hi = getattr(getattr(paper.faults.magnitude, f["kind"]), f["sensor"])
        x = f[param]
        assert lo <= abs(x) <= hi
        if f["kind"] in ("bias", "drift"):
            signs[x > 0] += 1
        else:
            assert x > 0
    assert signs[True] > 10 and signs[False] > 10


# -- calibration -----------------------------------------------------------------------


def test_calibration_trials_are_healthy_and_disjoint(paper: Campaign):
    cal = [calibration_trial(paper, j) for j in range(200)]
    assert all(t.healthy and t.fault is None and t.calibration for t in cal)
    assert calibration_trial(paper, 5) == cal[5]
    trial_seeds = {sample_trial(paper, i).seed for i in range(paper.trials.count)}
    assert len(trial_seeds) == paper.trials.count
    assert not trial_seeds & {t.seed for t in cal}
    assert cal[3].targets != sample_trial(paper, 3).targets
    assert len({len(t.targets) for t in cal}) == 3  # 1..3 changes, as the trials
    s = trial_scenario(paper, "uaic_cheb", cal[0])
    assert s.faults == [] and s.name.endswith("cal00000")


# -- malformed campaigns ---------------------------------------------------------------

Mutation = Callable[[dict[str, Any]], None]


def _set(path: str, value: Any) -> Mutation:
    def apply(data: dict[str, Any]) -> None:
        node: Any = data
        *parents, last = path.split(".")
        for p in parents:
            node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
        node[int(last) if last.isdigit() else last] = value

    return apply


def _dup_variant(data: dict[str, Any]) -> None:
    data["variants"][1]["name"] = data["variants"][0]["name"]


def _no_variant_name(data: dict[str, Any]) -> None:
    del data["variants"][0]["name"]


BAD: list[tuple[str, Mutation, list[str]]] = [
    ("top-level typo", _set("seeds", 3), ["seeds", "did you mean 'seed'"]),
    ("section typo", _set("trials.cnt", 3), ["trials.cnt", "unknown key"]),
    ("deep typo", _set("faults.magnitude.bais", {}), ["faults.magnitude.bais", "'bias'"]),
    ("changes low > high", _set("targets.changes", [3, 1]), ["targets.changes", "low <= high"]),
    (
        "duration low > high",
        _set("faults.duration", [4.0, 0.5]),
        ["faults.duration", "low <= high"],
    ),
    ("box low > high", _set("targets.high", [1.2, -2.0]), ["targets.high", "high >= low"]),
    ("box length", _set("targets.low", [0.0, 0.0, 0.0]), ["targets.low", "2 joint angles"]),
    ("unknown kind", _set("faults.kinds", ["freeze", "stuck"]), ["faults.kinds[1]", "'dropout'"]),
    ("unknown sensor", _set("faults.sensors", ["lidar"]), ["faults.sensors[0]", "'camera'"]),
    ("repeated sensor", _set("faults.sensors", ["camera", "camera"]), ["faults.sensors", "once"]),
    ("duplicate variant", _dup_variant, ["variants[1].name", "unique"]),
    ("variant without name", _no_variant_name, ["variants[0].name", "required"]),
    ("bad variant name", _set("variants.0.name", "a b"), ["variants[0].name", "letters"]),
    ("unknown variant kind", _set("variants.6.kind", "kalman"), ["variants[6].kind", "'ukf'"]),
    ("missing base", _set("base", "nowhere/missing.toml"), ["base", "missing.toml"]),
    ("fraction > 1", _set("faults.moving_fraction", 1.5), ["faults.moving_fraction", "<= 1"]),
    (
        "negative gain",
        _set("faults.magnitude.gain.encoder", [-1.0, 1.5]),
        ["faults.magnitude.gain.encoder[0]", "> 0"],
    ),
    ("too many changes", _set("targets.changes", [1, 9]), ["targets.changes", "need a run of 30"]),
    ("onset word", _set("faults.onset", "sometimes"), ["faults.onset", "moving_or_rest"]),
    ("onset too early", _set("faults.onset", [0.5, 10.0]), ["faults.onset", "faults.earliest"]),
    ("onset after end", _set("faults.onset", [5.0, 25.0]), ["faults.onset", "end of the run"]),
    ("count as text", _set("trials.count", "many"), ["trials.count", "integer"]),
    ("no variants", _set("variants", []), ["variants", "at least one [[variants]]"]),
    (
        "override typo",
        _set("variants.0.overrides.controller.typ", "aic"),
        ["variants[0].overrides.controller.typ", "'type'"],
    ),
    (
        "override value",
        _set("variants.2.overrides.fdi.method", "bayes"),
        ["variants[2].overrides.fdi.method", "'static_spe'"],
    ),
    (
        "override sampler key",
        _set("variants.0.overrides.targets", []),
        ["variants[0].overrides.targets", "sampler"],
    ),
    (
        "override seed",
        _set("variants.0.overrides.simulation", {"seed": 3}),
        ["variants[0].overrides.simulation.seed", "sampler"],
    ),
    (
        "healthy_max without static_spe",
        _set("variants.2.static_thresholds", "healthy_max"),
        ["variants[2].static_thresholds", "static_spe"],
    ),
    (
        "camera faults without a camera",
        _set("variants.0.overrides.sensors", {"camera": {"enabled": False}}),
        ["faults.sensors", "camera"],
    ),
    (
        "block longer than the run",
        _set("disturbances.block_duration", [1.0, 30.0]),
        ["disturbances.block_duration", "shorter than the run"],
    ),
    ("rest window empty", _set("faults.rest_after", 2.8), ["faults.rest_after", "min_gap"]),
]


@pytest.mark.parametrize(("mutate", "needles"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_malformed_campaign_is_one_line_naming_the_key(
    tmp_path: Path, mutate: Mutation, needles: list[str]
):
    data = copy.deepcopy(_data())
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    for needle in needles:
        assert needle in msg, msg


def test_unreadable_and_invalid_files(tmp_path: Path):
    with pytest.raises(ConfigError, match="no such campaign file"):
        load_campaign(tmp_path / "absent.toml")
    bad = tmp_path / "syntax.toml"
    bad.write_text("name = \n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_campaign(bad)
    assert "\n" not in str(info.value)
    broken_base = tmp_path / "base.toml"
    broken_base.write_text("[simulation]\ndurration = 3.0\n", encoding="utf-8")
    data = _data()
    data["base"] = "base.toml"
    camp = tmp_path / "c.toml"
    camp.write_text(tomli_w.dumps(data), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(camp)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(camp)) and "base" in msg
    assert "simulation.durration" in msg


def test_base_is_relative_to_the_campaign_file(tmp_path: Path):
    data = tomllib.loads(PAPER_MC.read_text(encoding="utf-8"))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text(
        (SCENARIOS / "paper_healthy.toml").read_text(encoding="utf-8"), encoding="utf-8"
    )
    data["base"] = "sub/base.toml"
    camp = tmp_path / "c.toml"
    camp.write_text(tomli_w.dumps(data), encoding="utf-8")
    c = load_campaign(camp)
    assert c.base_path == tmp_path / "sub" / "base.toml"
    assert sample_trial(c, 3) == sample_trial(load_campaign(PAPER_MC), 3)


def test_defaults_make_a_minimal_campaign(tmp_path: Path):
    camp = tmp_path / "min.toml"
    camp.write_text(
        f'base = "{SCENARIOS / "paper_healthy.toml"}"\n[[variants]]\nname = "base"\n',
        encoding="utf-8",
    )
    c = load_campaign(camp)
    assert c.trials.count == 100 and c.trials.healthy_every == 4
    assert c.run_duration == 20.0  # the base scenario's
    assert c.variant("base").kind == "scenario" and c.variant("base").title == "base"
    s = trial_scenario(c, "base", sample_trial(c, 0))
    assert s.controller.type == "uaic"
    with pytest.raises(ConfigError, match="no variant 'other'"):
        c.variant("other")


def test_panda_mc_loads_and_draws_goals_inside_the_gp_box():
    """campaigns/panda_mc.toml (no Pinocchio needed to load it): 200 trials, 50 healthy, and
    every goal of every trial inside the GP camera model's training box."""
    from ftaic.scenario import scenario_gp_box

    panda = load_campaign(CAMPAIGNS / "panda_mc.toml")
    assert panda.trials.count == 200 and panda.n_healthy == 50
    assert panda.n_joints == 7 and panda.camera_dim == 3
    assert {v.name for v in panda.variants} == {
        "uaic_dyn",
        "uaic_dyn_norec",
        "uaic_dyn_rl",
        "ukf_nis",
    }
    low, high = (np.asarray(b) for b in scenario_gp_box(panda.base_scenario))
    for i in range(0, 200, 7):
        for _, q in sample_trial(panda, i).targets:
            assert np.all(low < np.asarray(q)) and np.all(np.asarray(q) < high)


def test_the_mujoco_campaign_runs_panda_mc_s_first_trials_on_both_plants():
    """campaigns/panda_mujoco_mc.toml: panda_mc's first 40 trials (same seed and
    distributions), each variant on MuJoCo calibrated on its own plant, one with ±10 % model
    error (docs/urdf.md#a-campaign-on-mujoco)."""
    mujoco = load_campaign(CAMPAIGNS / "panda_mujoco_mc.toml")
    panda = load_campaign(CAMPAIGNS / "panda_mc.toml")
    assert mujoco.trials.count == 40 and mujoco.n_healthy == 10
    for i in range(mujoco.trials.count):
        assert sample_trial(mujoco, i) == sample_trial(panda, i)
    plants = {v.name: mujoco.variant_scenario(v.name).plant for v in mujoco.variants}
    assert all(p.engine == "mujoco" and p.calibrate_on == "plant" for p in plants.values())
    assert plants["mujoco_exact"].model_error.mass == 0.0
    error = plants["mujoco_err10"].model_error
    assert (error.mass, error.inertia, error.damping) == (0.1, 0.1, 0.1)


def test_the_out_of_distribution_campaign_is_paper_mc_drawn_otherwise(paper: Campaign):
    """paper_mc_ood.toml: another seed, a wider goal box, faster goal changes, more blocks,
    its variants calibrated on paper_mc's calibration trials (docs/campaigns.md)."""
    ood = load_campaign(PAPER_MC.parent / "paper_mc_ood.toml")
    assert ood.calibration_source.name == "paper_mc" and paper.calibration_source is paper
    assert ood.seed != paper.seed
    assert ood.targets.high[0] > paper.targets.high[0] and ood.targets.low[0] < paper.targets.low[0]
    assert ood.targets.min_gap < paper.targets.min_gap
    assert ood.targets.changes[1] > paper.targets.changes[1]
    assert ood.disturbances.block_probability > paper.disturbances.block_probability
    for v in ood.variants:
        assert ood.variant_data(v.name)["fdi"] == paper.variant_data(v.name)["fdi"]
        assert ood.variant_data(v.name)["controller"] == paper.variant_data(v.name)["controller"]


def test_a_calibration_campaign_must_hold_every_variant(tmp_path):
    text = (PAPER_MC.parent / "paper_mc_ood.toml").read_text()
    text = text.replace('name = "uaic_dyn"\n', 'name = "uaic_dyn_other"\n', 1)
    base = (PAPER_MC.parent / "../scenarios/paper_healthy.toml").resolve()
    text = text.replace('base = "../scenarios/paper_healthy.toml"', f'base = "{base}"')
    text = text.replace('calibration_campaign = "paper_mc.toml"',
                        f'calibration_campaign = "{PAPER_MC.resolve()}"')
    path = tmp_path / "ood.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="calibration_campaign: .* no variant 'uaic_dyn_other'"):
        load_campaign(path)
    path.write_text(text.replace(str(PAPER_MC.resolve()), "missing.toml"))
    with pytest.raises(ConfigError, match="calibration_campaign: got 'missing.toml'"):
        load_campaign(path)
