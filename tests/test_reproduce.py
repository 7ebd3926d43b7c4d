"""`wipcart reproduce` end to end: the paper's qualitative results on the simulation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wipcart.baselines import VARIANTS
from wipcart.cli import main
from wipcart.envs.params import nominal
from wipcart.experiments.benchmark import plots

from .conftest import record_bars


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The report's folder, its JSON and the progress bars the run made."""
    out = tmp_path_factory.mktemp("reproduction")
    with pytest.MonkeyPatch.context() as mp:
        bars = record_bars(mp)
        assert main(["reproduce", "--out", str(out)]) == 0
    return out, json.loads((out / "reproduction.json").read_text()), bars


def test_observer_estimate_settles_near_4_s_at_a_height_not_identified_on(report):
    s, obs = report[1]["summary"], report[1]["observer"]
    assert obs["height_m"] not in obs["identification_heights_m"]
    assert s["observer_steady_error_rel"] < 0.05  # against the force's u . d
    assert 3.0 <= s["observer_settling_time_s"] <= 5.0


def test_offsets_are_linear_in_the_force_and_the_pitch_offset_is_the_linear_models(report):
    # Fig. 7: LQR alone under a known force F at height h on the body. The closed loop is
    # linear in the force (the offsets per newton agree within 1 %), and the pitch offset is
    # the linear model's equilibrium -(A + B f)^-1 G [F h, F r_w] within 3 %.
    import gymnasium as gym

    from wipcart.baselines import LinearModel, make

    obs = report[1]["observer"]
    p = dict(gym.make("wipcart/ObserverTest-v2", randomize=False).unwrapped.nominal_params)
    model = LinearModel.from_params(p)
    f = np.asarray(make("lqr", params=p, dt=0.01).gains).reshape(1, 4)
    per_newton = np.array(
        [
            [o["pitch_offset_rad"] / o["force_n"], o["wheel_offset_m"] / o["force_n"]]
            for o in obs["offsets"]
        ]
    )
    assert len(per_newton) == 4
    np.testing.assert_allclose(per_newton, np.tile(per_newton[0], (4, 1)), rtol=0.01)
    for o in obs["offsets"]:
        d = o["force_n"] * np.array([obs["height_m"], p["wheel_radius_m"]])
        equilibrium = -np.linalg.solve(model.A + model.B @ f, model.G @ d)
        assert o["pitch_offset_rad"] == pytest.approx(equilibrium[0], rel=0.03)


def test_ramp_errors(report):
    s = report[1]["summary"]
    assert 0.3 <= s["ramp_error_no_ff_m"] <= 0.5  # paper 0.4 m, by the calibration rule
    assert s["ramp_error_ff_m"] <= 0.15  # paper 0.1 m, with the identified D
    assert s["cart_ramp_steady_error_m"] <= 0.2  # paper 0.12 m
    # The ablations: a D that is not the equivalent pitch torque's over-compensates a slope.
    assert s["ramp_error_lqr_dob_ff_handforce_m"] > s["ramp_error_no_ff_m"]
    assert s["ramp_error_lqr_dob_ff_analytic_m"] > s["ramp_error_no_ff_m"]
    assert s["D_identified_rel_error"] < 1e-4  # measured 3e-5: the rests are simulated


def test_the_gap_to_the_paper_is_measured_on_the_same_episodes(report):
    s, gap = report[1]["summary"], report[1]["gap"]
    # The nominal case is the table's own episode: the same number, to the bit.
    assert gap["nominal"]["wipcart/RampTraverse-v2"] == s["ramp_error_ff_m"]
    assert gap["nominal"]["wipcart/PushCartRamp-v2"] == s["cart_ramp_steady_error_m"]
    # A D off in scale under- or over-compensates the slope: a larger error either way.
    for case in ("D scaled x 0.8", "D scaled x 1.25"):
        for env_id, nominal_error in gap["nominal"].items():
            assert gap[case][env_id] > 1.2 * nominal_error, (case, env_id)
    # A bound met far below the paper's value is reported as such, not as agreement.
    md = (report[0] / "reproduction.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| 10° ramp, with comp"))
    ratio = report[1]["paper"]["ramp_error_ff_m"] / s["ramp_error_ff_m"]
    assert row.split(" | ")[3] == (
        "yes" if ratio <= 2 else f"smaller: {ratio:.1f}× below (see below)"
    )


def test_cart_ramp_breakaway_and_overshoot(report):
    r = report[1]
    brk = r["cart_ramp"]["breakaway"]["lqr_dob_ff"]
    assert 1.0 < brk["time_s"] < 6.0
    # The paper's Fig. 13-14: the grip force peaks at breakaway, where it must overcome the
    # static friction, then dips as the cart slides, but not below the kinetic friction
    # that the moving cart still needs (it accelerates). The paper's dip is about the
    # static-to-kinetic gap (12 to 7 N); converged physics (-v2, Euler) dips by 1.4 N, and
    # -v1's 6.5 N was an artefact of MuJoCo 4.1's implicitfast at 2 ms (docs/physics.md).
    cart = nominal()
    static, kinetic = cart["cart_static_friction_n"], cart["cart_kinetic_friction_n"]
    assert brk["grip_peak_n"] >= static
    assert kinetic <= brk["grip_dip_after_n"] < brk["grip_peak_n"]
    # ... and the wheel overshoots its reference after it, by centimetres: the hand-force D
    # over-compensates the slope by metres.
    assert 0.0 < brk["max_overshoot_after_m"] < 0.1
    assert r["cart_ramp"]["breakaway"]["lqr_dob_ff_handforce"]["max_overshoot_after_m"] > 1.0


def test_detector_catches_bumps_and_stays_quiet_without_them(report):
    det = report[1]["detector"]
    assert det["bumps"] > 50
    # Measured on held-out test episodes, not on the seeds the threshold was chosen on (95 %
    # there, 99 % in the first release, which measured on those seeds).
    assert det["detection_rate_above_1_5x_threshold"] >= 0.9
    assert det["latency_median_s"] <= 0.1
    # 1 alarm far from any bump in 30 held-out episodes (0 on the threshold's seeds).
    assert det["alarms_not_near_a_bump"] <= 0.1 * det["episodes"]
    for per_env in det["false_alarms_bump_free"].values():
        assert sum(per_env.values()) == 0


def test_every_variant_has_its_own_plot_style_and_can_be_plotted(tmp_path):
    colours, labels = zip(*(plots.variant_style(name) for name in VARIANTS), strict=True)
    assert len(set(colours)) == len(set(labels)) == len(VARIANTS)  # told apart in one legend
    t = np.linspace(0.0, 1.0, 11)
    traces = {name: {"time_s": t, "x_ref": t, "x": k * t} for k, name in enumerate(VARIANTS)}
    assert plots.wheel_figure(tmp_path, traces, "all.png", "every variant") == "all.png"
    with pytest.raises(ValueError, match=r"unknown controller variant 'pid'; valid ones are"):
        plots.variant_style("pid")


def test_the_report_gives_every_row_s_margins_and_the_rows_under_real_sensing(report):
    import gymnasium as gym

    from wipcart.baselines import margins
    from wipcart.calibration.factory import controller
    from wipcart.experiments.paper.reproduce import COMPARED, MARGIN_DELAYS, TUNED_IDS

    r = report[1]
    tuned = [f"lqr_dob_ff_tuned ({i.split('/')[1]})" for i in TUNED_IDS]
    assert set(r["margins"]) == {*COMPARED, *tuned}
    env = gym.make("wipcart/RampTraverse-v2", randomize=False, sensor_noise_scale=0)
    assert r["margins"]["lqr_dob_ff"]["1"] == margins.margins(controller("lqr_dob_ff", env), 1)
    # The tuner's own constraint, read back: every shipped -v2 tuned row keeps 6 dB / 30 deg
    # with the id's one period of delay.
    for name in tuned:
        assert r["margins"][name]["1"]["gain_margin_db"] >= 6.0, name
        assert r["margins"][name]["1"]["phase_margin_deg"] >= 30.0, name
    assert list(r["margins"]["lqr"]) == [str(d) for d in MARGIN_DELAYS]
    md = (report[0] / "reproduction.md").read_text()
    assert "## Loop margins" in md and "## With -v2's default sensing" in md
    # Real sensing changes what the controllers see, so their errors move.
    sensed = r["sensing"]["rows"]["wipcart/RampTraverse-v2"]["lqr_dob_ff"]["steady_error_m"]
    assert sensed != r["summary"]["ramp_error_ff_m"]
    assert set(r["sensing"]["detector"]) == {"ideal", "default (-v2)", "2x noise"}


def test_the_committed_report_is_what_reproduce_writes_now(report):
    # No clock or run-dependent field enters the report: rerun into docs/results/reproduction, the
    # committed files stay as they are unless a result moves (then regenerate them).
    out, r, _ = report
    committed = Path(__file__).parents[1] / "docs" / "results" / "reproduction"
    assert (out / "reproduction.md").read_text() == (committed / "reproduction.md").read_text()
    assert not {k for k in r if "time" in k}


def test_one_progress_bar_counts_every_experiment_of_the_run(report):
    from wipcart.experiments.paper.reproduce import EXPERIMENTS

    assert [(b.desc, b.n, b.total) for b in report[2]] == [
        ("reproduce", len(EXPERIMENTS), len(EXPERIMENTS))
    ]


def test_no_progress_reaches_the_run_and_makes_no_bar(tmp_path, monkeypatch, bars, capfd):
    # The experiments replaced by instant ones (the real run is the fixture's, minutes):
    # without a bar nothing is written to stderr by the experiments' loop.
    from wipcart.experiments.paper import reproduce

    ran = []
    fake = {name: (lambda done, name=name: ran.append(name)) for name in reproduce.EXPERIMENTS}
    monkeypatch.setattr(reproduce, "EXPERIMENTS", fake)
    reproduce._run_experiments(progress=False)
    assert ran == list(fake) and bars == [] and capfd.readouterr().err == ""
    seen = {}

    def run(out, *, progress):
        seen["progress"] = progress
        return {"summary": {}}

    monkeypatch.setattr(reproduce, "run", run)
    assert main(["reproduce", "--out", str(tmp_path), "--no-progress"]) == 0
    assert seen == {"progress": False}
