"""The default engine on the simulator's ankle walks (the seed's placement), at two rates.

Regression bounds, looser than the benchmark targets (tests/benchmarks/ reports the figures).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shimmerlive.algorithms.engine import DefaultEngine
from shimmerlive.records import DeviceInfo, Label, SampleBlock
from shimmerlive.sim import parse_scenario, simulate

SCENARIO = """
sample_rate_hz = 51.2
seed = 4
[sensor]
placement = "ankle"
side = "right"
mount_rpy_deg = [4.6, -14.5, 0]
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 12
[[segment]]
kind = "walk"
label = "there and back"
cadence_ppm = 85
path = [["straight", 8], ["turn", 180], ["straight", 8]]
[[segment]]
kind = "stand"
seconds = 8
"""


@pytest.mark.parametrize("rate", [51.2, 204.8])
def test_ankle_walk_strides_stance_and_lengths(rate: float) -> None:
    sim = simulate(parse_scenario(SCENARIO), rate_hz=rate)
    truth = sim.truth
    eng = DefaultEngine(
        DeviceInfo(device="right", placement="ankle", sample_rate_hz=sim.sample_rate_hz), None
    )
    tw = truth.walks[0]
    eng.add_label(Label(tw.label, start_s=tw.start_s - 2.0, end_s=tw.end_s + 2.0))
    n = len(sim.t_s)
    for a in range(0, n, 100):
        b = min(n, a + 100)
        ch = {k: sim.channels[k][a:b] for k in ("accel_ln", "accel_wr", "gyro")}
        eng.update(SampleBlock("right", sim.t_s[a:b], np.arange(a, b), ch))
    eng.finish()
    res = eng.result()

    # every true stance phase overlaps a detected one and vice versa
    def overlap(x, y) -> bool:
        return min(x.end_s, y.end_s) > max(x.start_s, y.start_s)

    assert all(any(overlap(t, e) for e in res.stance_phases) for t in truth.stance_phases)
    assert all(any(overlap(e, t) for t in truth.stance_phases) for e in res.stance_phases)
    assert len(res.strides) == len(truth.strides)
    errs = []
    for ts in truth.strides:
        est = min(res.strides, key=lambda s: abs(s.end_s - ts.end_s))
        assert abs(est.end_s - ts.end_s) < 0.3
        errs.append(est.length_m - ts.length_m)
    assert np.mean(np.abs(errs)) < 0.05
    (walk,) = res.walks
    assert walk.label == "there and back"
    d = np.array([s.end_s - s.start_s for s in truth.strides])
    assert walk.step_frequency_ppm == pytest.approx(120.0 / d[1:-1].mean(), abs=0.6)
    # a 180° turn: heading of the last stride is opposite to the first
    turn = (res.strides[-1].heading_deg - res.strides[0].heading_deg) % 360.0
    assert turn == pytest.approx(180.0, abs=6.0)


def test_ankle_incremental_equals_batch() -> None:
    sim = simulate(parse_scenario(SCENARIO), rate_hz=51.2)
    n = len(sim.t_s)
    ch = {k: sim.channels[k] for k in ("accel_ln", "accel_wr", "gyro")}

    def run(edges: list[int]) -> tuple:
        eng = DefaultEngine(DeviceInfo(device="r", placement="ankle", sample_rate_hz=51.2), None)
        outs = []
        for a, b in itertools.pairwise(edges):
            blk = SampleBlock(
                "r", sim.t_s[a:b], np.arange(a, b), {k: v[a:b] for k, v in ch.items()}
            )
            outs.append(eng.update(blk))
        outs.append(eng.finish())
        res = eng.result()
        events = [e for o in outs for e in o.events]
        return res.strides, res.walks, res.stance_phases, events

    rng = np.random.default_rng(11)
    edges = [0]
    while edges[-1] < n:
        edges.append(min(n, edges[-1] + int(rng.integers(1, 97))))
    one = run([0, n])
    many = run(edges)
    assert one[0] and one == many


def _run_ankle(sim, settings=None) -> DefaultEngine:
    eng = DefaultEngine(
        DeviceInfo(device="right", placement="ankle", sample_rate_hz=sim.sample_rate_hz), settings
    )
    n = len(sim.t_s)
    step = round(sim.sample_rate_hz)
    for a in range(0, n, step):
        b = min(n, a + step)
        ch = {k: sim.channels[k][a:b] for k in ("accel_ln", "accel_wr", "gyro")}
        eng.update(SampleBlock("right", sim.t_s[a:b], np.arange(a, b), ch))
    eng.finish()
    return eng


def test_the_sensor_height_above_the_ankle_is_learnt_from_the_walk() -> None:
    # a unit strapped 15 cm above the joint, not the 8 cm the engine starts from: walking at
    # 110 steps/min, the shank's turn in mid-stance tells the height, and the strides come out
    # right instead of 3-8 cm short (docs/algorithms.md, "the ankle's lever arm")
    from shimmerlive.sim import GaitParameters

    scenario = parse_scenario(
        SCENARIO.replace("cadence_ppm = 85", "cadence_ppm = 110").replace(
            '[["straight", 8], ["turn", 180], ["straight", 8]]', '[["straight", 40]]'
        )
    )
    sim = simulate(scenario, rate_hz=102.4, params=GaitParameters(shank_sensor_height_m=0.15))
    learnt, fixed = _run_ankle(sim), _run_ankle(sim, {"lever_arm_estimate": False})
    assert fixed.lever_arm_m == 0.08 and learnt.settings["zupt_lever_arm_m"] == learnt.lever_arm_m
    assert 0.12 < learnt.lever_arm_m < 0.17
    truth = [s.length_m for s in sim.truth.strides]

    def bias(eng: DefaultEngine) -> float:
        got = [
            min(eng.strides, key=lambda s: abs(s.end_s - t.end_s)).length_m
            for t in sim.truth.strides
        ]
        return float(np.mean(np.subtract(got, truth)))

    assert bias(fixed) < -0.04  # the fixed 8 cm: every stride short
    assert abs(bias(learnt)) < 0.5 * abs(bias(fixed))


RECTANGLE = """
sample_rate_hz = 204.8
seed = 12
[sensor]
placement = "ankle"
side = "right"
mount_rpy_deg = [0, 0, -30]
noise = "shimmer3"
[[segment]]
kind = "stand"
seconds = 10
[[segment]]
kind = "walk"
label = "rectangle"
cadence_ppm = 130
path = [["straight", 10], ["turn", 90], ["straight", 5], ["turn", 90], ["straight", 10],
        ["turn", 90], ["straight", 5]]
[[segment]]
kind = "stand"
seconds = 10
"""


def test_the_step_frequency_is_timed_by_the_heel_strikes() -> None:
    """The validation grid's worst step-frequency walk (ankle, 204.8 Hz, 130 steps/min, the
    rectangle, seed 12): the mid-stance cutting the strides lies 49 ms before the true middle
    of the stance the timed strides start from and 80 ms before it in the one they end in (the
    first after a corner), which made the walk 0.24 ppm fast over its 18 timed strides (0.29
    against the contacts' truth). Timed from heel strike to heel strike (the engine's
    contacts are within 3 ms of the truth's here) it is within 0.05 ppm of the truth: the
    simulator's own stride times, initial contact to initial contact."""
    sim = simulate(parse_scenario(RECTANGLE))
    eng = _run_ankle(sim)
    (walk,) = eng.result().walks
    truth = sim.truth
    assert walk.strides == len(truth.strides) == 22
    trim = 1 + eng.settings["steady_state_trim_strides"]
    timed = truth.strides[trim:-trim]  # the strides the preset times

    def contact(t_s: float) -> float:  # the true initial contact of the stance holding t_s
        return next(st.start_s for st in truth.stance_phases if st.start_s <= t_s <= st.end_s)

    true_ppm = 120.0 * len(timed) / (contact(timed[-1].end_s) - contact(timed[0].start_s))
    assert walk.step_frequency_ppm == pytest.approx(true_ppm, abs=0.05)
    mids = 120.0 / np.mean([s.end_s - s.start_s for s in timed])  # the mid-stance truth
    assert walk.step_frequency_ppm == pytest.approx(mids, abs=0.2)
    old = _run_ankle(sim, {"step_frequency_from_contacts": False}).result().walks[0]
    assert old.step_frequency_ppm - true_ppm > 0.2
