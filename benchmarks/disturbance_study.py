"""Tell a `block` disturbance from a sensor fault, offline (issue #12, item 2).

Method (docs/disturbance_study.md):

1. Runs of scenarios/paper_healthy.toml in ``fdi_mode = "monitor"`` record the readings
   y_q, y_dq, y_v, the applied torque u and the three tests' residuals (C, P, V).
2. New residuals, offline from the readings and u only (planar arm: M, C, D, G):
   E   the innovation y_q,k − q̂⁻_k of an encoder-only observer: the robot model driven by
       u, corrected by the encoders alone (α–β gains, bandwidth OMEGA_E);
   Vel the velocity sensor's one-step dynamics innovation
       y_dq,k − [y_dq,k−1 + dt M⁻¹(y_q,k−1)(u_k−1 − C y_dq,k−1 − D y_dq,k−1 − G(y_q,k−1))];
   MO  the discrete generalized-momentum observer on the readings (De Luca and Mattone
       2003), r = K_O (p − ∫(u + Cᵀ y_dq − D y_dq − G + r) dt − p0), p = M(y_q) y_dq;
   Kc  camera against the GP at the encoder reading, y_v − g_v(y_q) (no dynamics);
   Kv  encoders against the velocity sensor, y_q,k − y_q,k−W − dt Σ_{j=k−W}^{k−1} y_dq,j
       (exact for the Euler plant; no dynamics).
3. Whitening: C, P, V per step (time-varying, as the detector ships); the new residuals
   with static (pooled) moments: their healthy distribution does not depend on the
   trajectory (exact model, known u), and a block leaves the calibrated trajectory.
   CUSUMs as benchmarks/sequential_study.py (two-sided mean, ν = 0.5 and 2; variance,
   λ = 2, per sensor block); scale = 95th percentile of the per-run maxima over R_cal
   runs; per source group a union level = its largest scaled maximum over R_thr runs.
4. The rule (per trial): the detector's alarm opens a decision window; "sensor fault" as
   soon as a consistency group (Kc, Kv) crosses its level, "disturbance" when E and the
   velocity group both crossed since H steps before the alarm and no consistency group
   did, "sensor fault" when the window (T_WAIT or 2·T_WAIT steps; the recommended rule:
   100) closes undecided. A disturbance stays one while the detector alarms and the
   consistency groups are silent; 500 quiet steps end it.
5. Measured on R_fa further healthy runs, on block disturbances (onsets × durations) and
   on sensor faults (kind × sensor × 4σ, 8σ, freeze) from 8 s, 50 runs per case.

Run (about 4 min on one core once the library's numba cache is warm; prints Markdown):

    PYTHONPATH=src taskset -c 1 .venv/bin/python benchmarks/disturbance_study.py
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sequential_study as sq  # noqa: E402  (its CUSUM kernel, whitening and fault helper)

from ftaic.campaign.stats import wilson_interval  # noqa: E402
from ftaic.diagnosis import calibration as cal  # noqa: E402
from ftaic.diagnosis.moments import MomentAccumulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TESTS = sq.TESTS
NEW = ("E", "Vel", "MO", "Kc", "Kv")  # 2 channels each on the planar arm
SOURCES = ("M", *NEW)  # M: the detector's tests C, P, V together
NUS, LAMBDA, Z2_CLIP, SCALE_Q = (0.5, 2.0), 2.0, 25.0, 95.0
OMEGA_E, K_O, W_KV = 10.0, 50.0, 10  # E's bandwidth (rad/s), MO's gain (1/s), Kv's window
WARMUP = 10  # first steps without the new residuals (Kv needs W_KV readings)
ALPHA = 0.05
LOOKBACK, T_WAIT, QUIET = 20, 50, 500  # steps: E/Vel evidence from H before the alarm;
# the decision window (the variants use T_WAIT and 2·T_WAIT); quiet steps to leave 'disturbance'
SIGMA = sq.SIGMA
FAULT_ONSET, SIZES, KINDS = 8.0, (4, 8), ("bias", "drift", "noise", "gain")
BLOCK_ONSETS = (0.25, 0.5, 1.0, 2.0, 7.6, 7.75, 8.5, 9.5, 5.0, 15.0)  # last two: at rest
BLOCK_DURATIONS = (0.2, 0.5, 1.0)
RELEASE = 1000  # steps after the block counted as its release transient
STUDY_ENTROPY, BATCH = 2_026_012, 50
VARIANTS = {  # name: (trigger, velocity-evidence group, decision window in steps)
    "CUSUM, Vel, 50": ("cusum", "Vel", T_WAIT),
    "CUSUM, Vel, 100": ("cusum", "Vel", 2 * T_WAIT),
    "CUSUM, MO, 50": ("cusum", "MO", T_WAIT),
    "today, Vel, 50": ("today", "Vel", T_WAIT),
}
MAIN = "CUSUM, Vel, 100"  # the recommended rule


@numba.njit(cache=False)
def _dyn(p, q, dq, u):  # noqa: ANN001
    """q̈ = M⁻¹(u − C q̇ − D q̇ − G) of the planar arm, and M, Cᵀq̇, G (closed form)."""
    I1, I2, m1, m2, L1, l1, l2, g, d1, d2 = p
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    m11 = I1 + I2 + l1 * l1 * m1 + m2 * (L1 * L1 + l2 * l2 + 2 * L1 * l2 * c2)
    m12 = I2 + m2 * (l2 * l2 + L1 * l2 * c2)
    m22 = I2 + l2 * l2 * m2
    h = L1 * l2 * m2 * s2
    cq0 = -h * dq[1] * dq[0] - h * (dq[0] + dq[1]) * dq[1]
    cq1 = h * dq[0] * dq[0]
    ctq0 = -h * dq[1] * dq[0] + h * dq[0] * dq[1]  # (Cᵀ q̇)_0
    ctq1 = -h * (dq[0] + dq[1]) * dq[0]  # (Cᵀ q̇)_1
    g0 = g * (m1 * l1 * c1 + m2 * (l2 * c12 + L1 * c1))
    g1 = g * m2 * l2 * c12
    f0 = u[0] - cq0 - d1 * dq[0] - g0
    f1 = u[1] - cq1 - d2 * dq[1] - g1
    det = m11 * m22 - m12 * m12
    a0 = (m22 * f0 - m12 * f1) / det
    a1 = (m11 * f1 - m12 * f0) / det
    return a0, a1, m11, m12, m22, ctq0, ctq1, g0, g1


@numba.njit(cache=False)
def observers(yq, ydq, u, p, dt, omega, ko, w, q0, dq0):  # noqa: ANN001
    """E, Vel, MO, Kv per run and step (B, K, 2 each); NaN where undefined. E starts at
    the scenario's initial state (q0, dq0), as the controller's belief does."""
    B, K, _ = yq.shape
    out = np.full((B, K, 8), np.nan)
    lam = 1.0 - omega * dt
    ga, gb = 1.0 - lam * lam, (1.0 - lam) ** 2
    d = np.array([p[8], p[9]])
    for b in range(B):
        qh = q0.copy()
        dqh = dq0.copy()
        S = np.zeros(2)
        r = np.zeros(2)
        _, _, m11, m12, m22, _, _, _, _ = _dyn(p, yq[b, 0], ydq[b, 0], u[b, 0])
        p0 = np.array([m11 * ydq[b, 0, 0] + m12 * ydq[b, 0, 1],
                       m12 * ydq[b, 0, 0] + m22 * ydq[b, 0, 1]])  # fmt: skip
        csum = np.zeros((K + 1, 2))
        for k in range(K):
            csum[k + 1] = csum[k] + ydq[b, k]
        for k in range(1, K):
            # E: the encoder-only observer, predict with the model and u_{k-1}, then correct
            a0, a1, _, _, _, _, _, _, _ = _dyn(p, qh, dqh, u[b, k - 1])
            qp0, qp1 = qh[0] + dt * dqh[0], qh[1] + dt * dqh[1]
            dqp0, dqp1 = dqh[0] + dt * a0, dqh[1] + dt * a1
            n0, n1 = yq[b, k, 0] - qp0, yq[b, k, 1] - qp1
            out[b, k, 0], out[b, k, 1] = n0, n1
            qh[0], qh[1] = qp0 + ga * n0, qp1 + ga * n1
            dqh[0], dqh[1] = dqp0 + gb / dt * n0, dqp1 + gb / dt * n1
            # Vel: the velocity sensor's one-step dynamics innovation
            a0, a1, m11, m12, m22, ct0, ct1, g0, g1 = _dyn(p, yq[b, k - 1], ydq[b, k - 1],
                                                           u[b, k - 1])  # fmt: skip
            out[b, k, 2] = ydq[b, k, 0] - ydq[b, k - 1, 0] - dt * a0
            out[b, k, 3] = ydq[b, k, 1] - ydq[b, k - 1, 1] - dt * a1
            # MO: S_k = S_{k-1} + dt(β_{k-1} + r_{k-1}); r_k = K_O(p_k − p0 − S_k)
            S[0] += dt * (u[b, k - 1, 0] + ct0 - d[0] * ydq[b, k - 1, 0] - g0 + r[0])
            S[1] += dt * (u[b, k - 1, 1] + ct1 - d[1] * ydq[b, k - 1, 1] - g1 + r[1])
            _, _, m11, m12, m22, _, _, _, _ = _dyn(p, yq[b, k], ydq[b, k], u[b, k])
            pk0 = m11 * ydq[b, k, 0] + m12 * ydq[b, k, 1]
            pk1 = m12 * ydq[b, k, 0] + m22 * ydq[b, k, 1]
            r[0], r[1] = ko * (pk0 - p0[0] - S[0]), ko * (pk1 - p0[1] - S[1])
            out[b, k, 4], out[b, k, 5] = r[0], r[1]
            # Kv: encoders against the velocity sensor over the last w steps (no dynamics)
            # (of the two alignments, velocity over [k−w, k) or (k−w, k], the smaller: a
            # one-sample timing slip between the sensors is no inconsistency)
            if k >= w:
                for j in range(2):
                    dy = yq[b, k, j] - yq[b, k - w, j]
                    fwd = dy - dt * (csum[k, j] - csum[k - w, j])
                    bwd = dy - dt * (csum[k + 1, j] - csum[k - w + 1, j])
                    out[b, k, 6 + j] = fwd if abs(fwd) <= abs(bwd) else bwd
    return out


@numba.njit(cache=False)
def decide(alarm, ev_e, ev_v, ev_k, lookback, t_wait, quiet):  # noqa: ANN001
    """The per-trial rule on per-step flags (B, K) → label (B, K) int8:
    0 nothing, 1 pending, 2 disturbance, 3 sensor fault (see the module docstring)."""
    B, K = alarm.shape
    lab = np.zeros((B, K), np.int8)
    for b in range(B):
        state, ka, last_e, last_v, calm = 0, 0, -(1 << 30), -(1 << 30), 0
        for k in range(K):
            if ev_e[b, k]:
                last_e = k
            if ev_v[b, k]:
                last_v = k
            if state == 0 and alarm[b, k]:
                state, ka = 1, k
            if state == 1:
                if ev_k[b, k]:
                    state = 3
                elif last_e >= ka - lookback and last_v >= ka - lookback:
                    state = 2
                elif k - ka >= t_wait:
                    state = 3
            elif state == 2:
                if ev_k[b, k]:
                    state = 3
                else:
                    calm = 0 if (alarm[b, k] or ev_e[b, k] or ev_v[b, k]) else calm + 1
                    if calm >= quiet:
                        state, calm = 0, 0
            lab[b, k] = state
    return lab


class Study:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.base = sq.Study(argparse.Namespace(runs=args.runs, fault_seeds=args.seeds))
        self.healthy, self.setup, self.dt = self.base.healthy, self.base.setup, self.base.dt
        prm = self.setup.robot.params
        self.params = np.array([prm.I1z, prm.I2z, prm.m1, prm.m2, prm.L1, prm.Lg1, prm.Lg2,
                                prm.g, prm.d1, prm.d2])  # fmt: skip
        self.gp = self.setup.controller.camera
        self.q0 = np.asarray(self.healthy.robot.q0, dtype=float)
        self.dq0 = np.asarray(self.healthy.robot.dq0, dtype=float)
        self.fault_onset = round(FAULT_ONSET / self.dt)
        self.cost = np.zeros(3)  # seconds in the observers, in the GP; steps
        self.speed = 0.0  # Σ over the R_cal runs of y_dq per step (their mean: the speed)

    # -- residuals ----------------------------------------------------------------------
    def batches(self, scenario, seeds):  # noqa: ANN001
        for res, r in self.base.batches(scenario, seeds, record=("y_q", "y_dq", "y_v", "u")):
            t = time.perf_counter()
            new = observers(
                r.y_q,
                r.y_dq,
                r.u,
                self.params,
                self.dt,
                self.args.omega,
                K_O,
                W_KV,
                self.q0,
                self.dq0,
            )
            t1 = time.perf_counter()
            kc = r.y_v - self.gp.mean(r.y_q)
            self.cost += np.array(
                [t1 - t, time.perf_counter() - t1, r.y_q.shape[0] * r.y_q.shape[1]]
            )
            new = np.concatenate([new[..., :6], kc, new[..., 6:]], -1)
            new[:, :WARMUP] = np.nan
            yield res, new, r

    def whiten(self, res: dict, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z, d2n = sq.whiten(res, self.base.mom)
        with np.errstate(invalid="ignore"):
            zn = np.nan_to_num((new - self.new_mean) / self.new_sd)
        return np.concatenate([z, zn], -1), d2n

    def analyse(self, res: dict, new: np.ndarray, scale: np.ndarray | None = None):  # noqa: ANN201
        z, d2n = self.whiten(res, new)
        sc = np.ones(len(self.group_of)) if scale is None else scale
        peak, path = sq.cusum_kernel(z, np.array(NUS), self.block_of, self.n_blocks, LAMBDA,
                                     Z2_CLIP, sc, self.group_of, len(SOURCES))  # fmt: skip
        return z, d2n, peak, path

    def layout(self, dims: dict[str, int]) -> None:
        """Channels [C(6), P(4), V(2), E, Vel, MO, Kc, Kv (2 each)]; sensor blocks (C:
        encoder, velocity, camera; P: encoder, velocity; V; then one per new residual);
        statistic s → source group (0: M = C, P, V)."""
        src, block, nb = [], [], 0
        for t in TESTS:
            width = dims[t] // len(sq.BLOCKS[t])
            block += [nb + c // width for c in range(dims[t])]
            nb += len(sq.BLOCKS[t])
            src += [0] * dims[t]
        for i, _ in enumerate(NEW):
            block += [nb, nb]
            nb += 1
            src += [1 + i, 1 + i]
        block_src = [src[block.index(j)] for j in range(nb)]
        self.block_of, self.n_blocks = np.array(block), nb
        self.group_of = np.array([src[c] for _ in NUS for c in range(len(src))] + block_src)

    # -- calibration ----------------------------------------------------------------------
    def calibrate(self) -> dict:
        seeds = cal.calibration_seeds(cal.MOMENTS_KEY, self.args.runs)
        acc: dict[str, MomentAccumulator] = {}
        new_acc, onset_y = None, []
        for res, new, r in self.batches(self.healthy, seeds):
            onset_y.append(np.stack([r.y_q, r.y_dq, r.y_v])[:, :, self.fault_onset, 0])
            self.speed = self.speed + r.y_dq.sum(0)
            for t in TESTS:
                acc.setdefault(t, MomentAccumulator(*res[t].shape[1:])).add(res[t])
            if new_acc is None:
                new_acc = MomentAccumulator(new.shape[1], 1)
                new_tv = [MomentAccumulator(new.shape[1], 1) for _ in range(new.shape[2])]
            for c in range(new.shape[2]):
                new_tv[c].add(new[..., c : c + 1])
        self.base.mom = {}
        for t, a in acc.items():
            m = a.moments("time_varying")
            sd = np.sqrt(np.diagonal(m.cov, axis1=-2, axis2=-1))
            self.base.mom[t] = {"mean": m.mean, "sd": np.where(sd > 0, sd, np.nan),
                                "chol": m.cholesky_full()}  # fmt: skip
        self.speed = np.abs(self.speed / self.args.runs).max(-1)  # (K,) max_j |mean y_dq_j|
        self.base.onset_y = dict(
            zip(SIGMA, np.abs(np.concatenate(onset_y, 1).mean(1)), strict=True)
        )
        stat = [a.moments("static") for a in new_tv]
        self.new_mean = np.array([m.mean[0, 0] for m in stat])
        self.new_sd = np.array([np.sqrt(m.cov[0, 0, 0]) for m in stat])
        tv_sd = np.array([np.sqrt(a.moments("time_varying").cov[WARMUP:, 0, 0]) for a in new_tv])
        self.layout({t: a.sum.shape[-1] for t, a in acc.items()})
        peaks = [self.analyse(res, new)[2] for res, new, _ in self.batches(self.healthy, seeds)]
        self.scale = np.percentile(np.concatenate(peaks), SCALE_Q, axis=0)
        return {"tv_sd": tv_sd}

    def thresholds(self) -> dict:
        seeds = cal.calibration_seeds(cal.THRESHOLD_KEY, self.args.runs)
        gmax, dmax, lag = [], [], np.zeros((4, 10))
        for res, new, *_ in self.batches(self.healthy, seeds):
            z, d2n, _, path = self.analyse(res, new, self.scale)
            zn = z[:, WARMUP:, 12:]
            for ell in range(4):
                lag[ell] += np.sum(zn[:, : zn.shape[1] - ell] * zn[:, ell:], axis=(0, 1))
            gmax.append(path.max(1))
            dmax.append(d2n.max((1, 2)))
        self.gmax = np.concatenate(gmax)
        self.levels = self.gmax.max(0)
        dmax = np.concatenate(dmax)
        self.today = max(1.0 / ALPHA, float(dmax.max()))
        return {"acf": lag[1:] / lag[0]}

    # -- the rule -----------------------------------------------------------------------
    def flags(self, path: np.ndarray, d2n: np.ndarray) -> dict[str, np.ndarray]:
        above = path > self.levels
        f = {s: above[..., i] for i, s in enumerate(SOURCES)}
        f["K"] = f["Kc"] | f["Kv"]
        f["cusum"] = f["M"]
        f["today"] = d2n.max(-1) > self.today
        return f

    def labels(self, f: dict) -> dict[str, np.ndarray]:
        return {name: decide(f[trig], f["E"], f[vel], f["K"], LOOKBACK, wait, QUIET)
                for name, (trig, vel, wait) in VARIANTS.items()}  # fmt: skip

    def case(self, scenario, seeds, start: int = 0) -> dict:  # noqa: ANN001
        """Per variant the labels (B, K) int8, and per group its first crossing step from
        ``start`` on (−1: none)."""
        labs, first = [], []
        for res, new, *_ in self.batches(scenario, seeds):
            _, d2n, _, path = self.analyse(res, new, self.scale)
            f = self.flags(path, d2n)
            labs.append(self.labels(f))
            first.append({g: np.where(v[:, start:].any(1), v[:, start:].argmax(1) + start, -1)
                          for g, v in f.items()})  # fmt: skip
        lab = {n: np.concatenate([x[n] for x in labs]) for n in VARIANTS}
        return {"lab": lab, "first": {g: np.concatenate([x[g] for x in first]) for g in first[0]}}


# -- reporting ----------------------------------------------------------------------------
def first(mask: np.ndarray) -> np.ndarray:
    """First True step per run, −1 if none."""
    return np.where(mask.any(1), mask.argmax(1), -1)


def frac(x: np.ndarray) -> str:
    return f"{int(x.sum())}/{x.size}"


def med_ms(k: np.ndarray, ref: int, dt: float) -> str:
    d = (k[k >= 0] - ref) * dt * 1e3
    return f"{np.median(d):.0f}" if d.size else "–"


def report_calibration(st: Study, extra: dict, th: dict) -> None:
    a = st.args
    print(f"## Settings\n\nR_cal = R_thr = R_fa = {a.runs}; {a.seeds} runs per case; CUSUM "
          f"ν = {NUS}, variance λ = {LAMBDA}; scale = {SCALE_Q:g}th percentile of the R_cal "
          f"per-run maxima; E bandwidth {a.omega:g} rad/s, K_O = {K_O:g} 1/s, Kv window "
          f"{W_KV} steps; rule: look-back {LOOKBACK}, window {T_WAIT} or {2 * T_WAIT}, quiet "
          f"{QUIET} steps; "
          f"today's test at α = {ALPHA}.\n")  # fmt: skip
    names = [f"{s}[{j}]" for s in NEW for j in range(2)]
    rows = []
    for c, n in enumerate(names):
        tv = extra["tv_sd"][c]
        rows.append([n, f"{st.new_mean[c]:.2e}", f"{st.new_sd[c]:.2e}",
                     f"{tv.min() / st.new_sd[c]:.2f}–{tv.max() / st.new_sd[c]:.2f}",
                     *[f"{th['acf'][ell, c]:.2f}" for ell in range(3)]])  # fmt: skip
    print("## New residuals on healthy runs (static moments; per-step sd relative to it)\n")
    sq.table(["channel", "mean", "sd", "per-step sd / sd (min–max)", "ρ1", "ρ2", "ρ3"], rows)
    rows = [
        [s, f"{st.levels[i]:.2f}", f"{np.median(st.scale[st.group_of == i]):.1f}"]
        for i, s in enumerate(SOURCES)
    ]
    rows.append(["today (d²/n_r)", f"{st.today:.2f}", "–"])
    print("## Union level per group (largest scaled maximum over the R_thr runs)\n")
    sq.table(["group", "level", "median scale"], rows)


def report_healthy(st: Study) -> None:
    seeds = [np.random.SeedSequence(STUDY_ENTROPY, spawn_key=(0, i)) for i in range(st.args.runs)]
    o = st.case(st.healthy, seeds)
    print("## Healthy runs (R_fa, no block, no fault)\n")
    rows = []
    for g in (*SOURCES, "K", "today"):
        n = int((o["first"][g] >= 0).sum())
        lo, hi = wilson_interval(n, len(seeds))
        rows.append([g, f"{n}/{len(seeds)}", f"[{lo:.3f}, {hi:.3f}]"])
    sq.table(["group crossing its level", "runs", "Wilson 95 %"], rows)
    rows = []
    for name, lab in o["lab"].items():
        n = int((lab == 2).any(1).sum())
        lo, hi = wilson_interval(n, len(seeds))
        rows.append([name, f"{n}/{len(seeds)}", f"[{lo:.3f}, {hi:.3f}]",
                     frac((lab == 3).any(1))])  # fmt: skip
    sq.table(["rule", "false 'disturbance' runs", "Wilson 95 %", "'sensor fault' runs"], rows)


def report_blocks(st: Study, seeds: list) -> dict:
    dt, rows, tot = st.dt, [], {n: [] for n in VARIANTS}
    sig_rows = []
    for t0 in BLOCK_ONSETS:
        for dur in BLOCK_DURATIONS:
            k0, k1 = round(t0 / dt), round((t0 + dur) / dt)
            s = st.healthy.updated({"disturbances": [{"kind": "block", "t_start": t0,
                                                      "duration": dur}]})  # fmt: skip
            o = st.case(s, seeds, k0)
            fr = o["first"]
            sig_rows.append([f"{t0:g}", f"{dur:g}", f"{st.speed[k0]:.3f}", *[med_ms(fr[g], k0, dt) + f" ({frac(fr[g] >= k0)})"
                             for g in ("cusum", "today", "E", "Vel", "MO", "Kc", "Kv")]])  # fmt: skip
            for name, lab in o["lab"].items():
                dist = first(lab[:, k0:] == 2)
                fault = lab == 3
                alarm = first(lab[:, k0:] >= 1)
                r = {"alarm": alarm >= 0, "d50": (dist >= 0) & (dist <= 50),
                     "dist": dist >= 0, "fault": fault[:, k0:].any(1),
                     "f_in": fault[:, k0:k1].any(1), "f_rel": fault[:, k1 : k1 + RELEASE].any(1),
                     "f_late": fault[:, k1 + RELEASE :].any(1), "pre": (lab[:, :k0] >= 1).any(1),
                     "moving": t0 not in (5.0, 15.0),
                     "idle": first(lab[:, k1:] == 0)}  # fmt: skip
                tot[name].append(r)
                if name == MAIN:
                    rows.append([f"{t0:g}", f"{dur:g}", frac(r["alarm"]), frac(r["d50"]),
                                 med_ms(dist, 0, dt), frac(r["dist"]), frac(r["fault"]),
                                 frac(r["f_in"]), frac(r["f_rel"]), frac(r["f_late"]),
                                 frac(r["pre"]), frac(r["idle"][r["dist"]] >= 0),
                                 med_ms(r["idle"][r["dist"]], 0, dt)])  # fmt: skip
    print("## Block disturbances: which groups cross, median first crossing (ms from onset)\n")
    print("speed: the healthy arm's max over joints of |mean y_dq| at the onset (R_cal runs).\n")
    sq.table(["onset (s)", "duration (s)", "speed (rad/s)", "CUSUM", "today", "E", "Vel", "MO",
              "Kc", "Kv"],
             sig_rows)  # fmt: skip
    print(f"## Block disturbances: the rule ({MAIN})\n")
    print(f"alarm: runs whose detector alarms from the onset; dist ≤ 50: reported as "
          f"disturbance within 50 ms of the onset; delay: median ms to 'disturbance'; fault: "
          f"'sensor fault' at any step from the onset (during the block, in its {RELEASE} ms "
          "release transient, later); pre: any alarm before the onset; idle: of the runs "
          f"reported as disturbance, those whose rule returns to 'nothing' ({QUIET} quiet "
          "steps) before the end, and the median ms from the release.\n")  # fmt: skip
    sq.table(["onset (s)", "duration (s)", "alarm", "dist ≤ 50 ms", "delay", "dist ever",
              "fault", "fault in block", "in release", "later", "pre", "idle", "after"],
             rows)  # fmt: skip
    return tot


def report_block_totals(tot: dict) -> None:
    print("## Block totals per rule variant (moving: onsets with the arm moving)\n")
    rows = []
    for name, rs in tot.items():
        for sel, label in ((lambda r: r["moving"], "moving"), (lambda r: True, "all")):
            x = [r for r in rs if sel(r)]
            cat = {k: np.concatenate([r[k] for r in x]) for k in ("alarm", "d50", "dist", "fault")}
            al = cat["alarm"]
            d_lo, _ = wilson_interval(int(cat["d50"].sum()), cat["d50"].size)
            _, f_hi = wilson_interval(int(cat["fault"].sum()), cat["fault"].size)
            rows.append([name, label, frac(al), frac(cat["d50"]),
                         f"{cat['d50'].mean():.3f} (≥ {d_lo:.3f})", frac(cat["fault"]),
                         f"{cat['fault'].mean():.3f} (≤ {f_hi:.3f})"])  # fmt: skip
    print("Rates with the Wilson 95 % bound on the side of the target.\n")
    sq.table(["rule", "blocks", "alarmed", "dist ≤ 50 ms", "rate", "sensor fault", "rate"],
             rows)  # fmt: skip


def report_faults(st: Study, seeds: list) -> None:
    cases = [(k, s, z) for k in KINDS for s in SIGMA for z in SIZES]
    cases += [("freeze", s, 0) for s in SIGMA]
    dt, k0, rows, tot = st.dt, st.fault_onset, [], {n: [] for n in VARIANTS}
    for kind, sensor, size in cases:
        s = st.healthy.updated({"faults": [st.base.fault(sensor, kind, size)]})
        o = st.case(s, seeds, k0)
        fr = o["first"]
        r = [kind, sensor, size or "–"]
        for name in (MAIN, *[n for n in VARIANTS if n != MAIN]):
            lab = o["lab"][name]
            dist = (lab[:, k0:] == 2).any(1)
            tot[name].append(dist)
            if name == MAIN:
                fault, alarm = first(lab[:, k0:] == 3), first(lab[:, k0:] >= 1)
                r += [frac(alarm >= 0), med_ms(alarm, 0, dt), frac(dist), frac(fault >= 0),
                      med_ms(fault, 0, dt)]  # fmt: skip
            else:
                fault = first(lab[:, k0:] == 3)
                r.append(f"{frac(dist)}, {med_ms(fault, 0, dt)}")
        r += [med_ms(fr[g], k0, dt) + f" ({frac(fr[g] >= k0)})" for g in ("E", "Vel", "Kc", "Kv")]
        r.append(frac((o["lab"][MAIN][:, :k0] >= 1).any(1)))
        rows.append(r)
    print(f"## Sensor faults from {FAULT_ONSET:g} s on channel 0 (size in σ; drift per s)\n")
    print("alarm: detector alarm from the onset, delay median ms; dist: reported as disturbance at any step "
          "from the onset; fault: reported as sensor fault, delay median ms from the onset; "
          "E … Kv: median first crossing (ms from the onset) and runs; pre: any alarm "
          "before the onset.\n")  # fmt: skip
    other = [n for n in VARIANTS if n != MAIN]
    sq.table(["kind", "sensor", "size", "alarm", "delay", "dist", "fault", "delay",
              *[f"dist, delay ({n})" for n in other], "E", "Vel", "Kc", "Kv", "pre"], rows)  # fmt: skip
    print(
        "Totals, sensor-fault runs reported as disturbance (Wilson 95 % upper bound): "
        + "; ".join(
            f"{n} {frac(x)} (≤ {wilson_interval(int(x.sum()), x.size)[1]:.4f})"
            for n, x in ((n, np.concatenate(v)) for n, v in tot.items())
        )
        + "\n"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=200, help="R_cal = R_thr = R_fa healthy runs")
    p.add_argument("--seeds", type=int, default=50, help="runs per block or fault case")
    p.add_argument("--only", choices=("blocks", "faults"), default=None)
    p.add_argument("--omega", type=float, default=OMEGA_E, help="E's bandwidth, rad/s")
    args = p.parse_args()
    t0 = time.perf_counter()
    st = Study(args)
    extra = st.calibrate()
    th = st.thresholds()
    report_calibration(st, extra, th)
    report_healthy(st)
    seeds = [np.random.SeedSequence(STUDY_ENTROPY, spawn_key=(1, i)) for i in range(args.seeds)]
    if args.only != "faults":
        report_block_totals(report_blocks(st, seeds))
    if args.only != "blocks":
        report_faults(st, seeds)
    c = st.cost
    print(
        f"Offline cost per trial-step (NumPy/numba, batch of {BATCH}): E, Vel, MO and Kv "
        f"{c[0] / c[2] * 1e9:.0f} ns, the GP at y_q {c[1] / c[2] * 1e9:.0f} ns\n"
    )
    print(f"Run time: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
