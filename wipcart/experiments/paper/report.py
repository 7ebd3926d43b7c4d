"""Markdown reports: paper vs simulation (``reproduce``)."""

from __future__ import annotations

import math
from typing import Any

from wipcart.baselines.lqr import CALIBRATION_ERROR_M, CALIBRATION_SLOPE_DEG
from wipcart.calibration import identify
from wipcart.core.tables import markdown_table
from wipcart.envs.scenarios import SCENARIOS
from wipcart.evaluation.metrics import STEADY_WINDOW_S

# A measured value within this fraction of the paper's agrees with it (4 s: 3-5 s).
AGREEMENT_REL = 0.25
# The columns of the tables of compared rows (with ideal and with -v2's sensing) and of the
# detector per sensing.
ERROR_COLUMNS = ("controller", "ramp steady", "ramp RMS", "cart steady", "cart RMS")
DETECTOR_COLUMNS = (
    "sensing",
    "bumps detected",
    "latency median / max",
    "false alarms, bump-free",
    "alarms away from bumps",
    "peak statistic, bump-free",
)


def _m(value: float) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.3f} m"


def _agree(ok: bool) -> str:
    return "yes" if ok else "**no**"


def _near(value: float, paper: float) -> bool:
    return (1 - AGREEMENT_REL) * paper <= value <= (1 + AGREEMENT_REL) * paper


def _below(value: float, paper: float) -> str:
    """A bound met far below the paper's value is not agreement: say by how much."""
    if value > paper:
        return "**no**"
    return "yes" if value >= paper / 2 else f"smaller: {paper / value:.1f}× below (see below)"


def _vec(v: list[float]) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _table(r: dict[str, Any]) -> list[str]:
    """The paper's experiments against the simulation's, one row each."""
    header = ["experiment", "paper", "simulation", "agrees", "note"]
    return [markdown_table(header, [*_observer_rows(r), *_ramp_rows(r)])]


def _observer_rows(r: dict[str, Any]) -> list[list[str]]:
    s, paper, obs = r["summary"], r["paper"], r["observer"]
    settling_s = paper["observer_settling_time_s"]
    obs_ok = s["observer_steady_error_rel"] < 0.05 and _near(
        s["observer_settling_time_s"], settling_s
    )
    return [
        [
            "observer on a known force (Fig. 6)",
            f"estimate approaches the applied value; settling ≈ {settling_s:g} s",
            f"estimate {obs['estimate_final_nm']:.2f} N m vs the force's "
            f"equivalent pitch torque {obs['equivalent_pitch_torque_nm']:.2f} N m "
            f"({100 * s['observer_steady_error_rel']:.1f} % off; moment F h = "
            f"{obs['applied_torque_nm']:.2f} N m); 2 % settling "
            f"{s['observer_settling_time_s']:.2f} s",
            _agree(obs_ok),
            f"force at {obs['height_m']:.1f} m, a height the identification "
            f"did not use ({', '.join(f'{h:.1f}' for h in obs['identification_heights_m'])} m); "
            f"the observer's rate is set for the paper's {settling_s:g} s, so the settling time "
            "checks the implementation, not a prediction",
        ],
        [
            "disturbance → offsets (Fig. 7)",
            "larger disturbance, larger psi and theta_w offsets",
            ", ".join(
                f"{o['force_n']:.0f} N: {math.degrees(o['pitch_offset_rad']):.1f} deg / "
                f"{o['wheel_offset_m']:.2f} m"
                for o in obs["offsets"]
            ),
            _agree(s["offsets_grow_with_force"]),
            "LQR only",
        ],
    ]


def _ramp_rows(r: dict[str, Any]) -> list[list[str]]:
    s, paper, obs = r["summary"], r["paper"], r["observer"]
    ramp, cart = r["ramp"]["rows"], r["cart_ramp"]["rows"]
    bx = r["cart_ramp"]["breakaway"]["lqr_dob_ff"]
    cal = r["calibration"]
    rest = next(e for e in cal["identification_experiments"] if e["slope_deg"] > 0)
    rest_error = -rest["wheel_offset_rad"] * cal["wheel_radius_m"]
    slowest = min(-p[0] for p in cal["closed_loop_poles"])
    return [
        [
            "10° ramp, no compensator (Fig. 10)",
            f"≈ {paper['ramp_error_no_ff_m']:g} m",
            f"{_m(s['ramp_error_no_ff_m'])} at the episode's end; {_m(rest_error)} at rest",
            _agree(_near(s["ramp_error_no_ff_m"], paper["ramp_error_no_ff_m"])),
            f"LQR weights calibrated on the linear model for {CALIBRATION_ERROR_M:.2f} m; the "
            f"{SCENARIOS['ramp_traverse'].episode_s:.0f} s episode ends before "
            f"the slowest closed-loop mode ({slowest:.2f} 1/s) settles, the "
            f"{identify.REST_S:g} s identification run does not",
        ],
        [
            "10° ramp, with compensator (Fig. 10)",
            f"≈ {paper['ramp_error_ff_m']:g} m",
            _m(s["ramp_error_ff_m"]),
            _below(s["ramp_error_ff_m"], paper["ramp_error_ff_m"]),
            "the paper's Eq. 15 with `D` identified by experiment; ablations: hand-force `D` "
            f"{_m(ramp['lqr_dob_ff_handforce']['steady_error_m'])}, `G [1, 1]` "
            f"{_m(ramp['lqr_dob_ff_analytic']['steady_error_m'])}",
        ],
        [
            "cart up the ramp, compensator (Fig. 13-14)",
            f"≈ {paper['cart_ramp_steady_error_m']:g} m steady; friction peaks at breakaway; "
            "overshoot after",
            f"{_m(s['cart_ramp_steady_error_m'])} steady; the cart "
            f"breaks away at {bx['time_s']:.2f} s, the grip force peaks at "
            f"{bx['grip_peak_n']:.2f} N and dips to {bx['grip_dip_after_n']:.2f} N; the wheel "
            f"leads its reference by up to {bx['max_overshoot_after_m']:.3f} m after it",
            _below(s["cart_ramp_steady_error_m"], paper["cart_ramp_steady_error_m"]),
            "ablations: hand-force `D` "
            f"{_m(cart['lqr_dob_ff_handforce']['steady_error_m'])}, `G [1, 1]` "
            f"{_m(cart['lqr_dob_ff_analytic']['steady_error_m'])}. The breakaway peak is small: "
            f"the nominal cart's static-to-kinetic drop ({cal['cart_static_friction_n']:g} to "
            f"{cal['cart_kinetic_friction_n']:g} N) comes while the robot still accelerates "
            f"it, and the {obs['designed_settling_time_s']:.0f}-s observer smooths it out of "
            "the estimate (Fig. 14)",
        ],
    ]


def _gap(r: dict[str, Any]) -> list[str]:
    gap = r["gap"]
    ids = list(next(iter(gap.values())))
    nominal = gap["nominal"]
    paper = r["paper"]
    return [
        "## Why the compensated errors are smaller than the paper's",
        "",
        f"With compensation the simulation leaves {_m(nominal[ids[0]])} on the ramp and "
        f"{_m(nominal[ids[1]])} with the cart (paper: about {paper['ramp_error_ff_m']:g} and "
        f"{paper['cart_ramp_steady_error_m']:g} m). `lqr_dob_ff`'s steady error on the same "
        "nominal episodes with what a real robot adds (noise, bias: mean over seeds "
        f"0-{r['gap_seeds'] - 1}):",
        "",
        markdown_table(
            ["case", *(f"`{i.split('/')[1]}` steady" for i in ids)],
            [[case, *(_m(row[i]) for i in ids)] for case, row in gap.items()],
        ),
        "",
        "Sensor noise, a delay and a pitch bias leave the errors where they are. A `D` off in "
        "scale can reach the paper's ramp error, but then misses its cart error by far, so no "
        "single scale error explains both. What the model leaves out and this table cannot "
        "try are the real drivetrain's effects (motor and gear friction, backlash, tyre "
        "compliance and rolling resistance): candidates, not a measured explanation.",
    ]


def _identification(r: dict[str, Any]) -> list[str]:
    cal = r["calibration"]
    gains = cal["lqr_gains_f"]
    gl = cal["gravity_torque_nm_per_rad"]
    return [
        "## The identified D",
        "",
        'The paper obtained `D` "through experimentation". `wipcart identify` repeats that in '
        f"simulation: under the plain LQR the robot rests ({identify.REST_S:g} s, averaged over "
        f"the last {identify.AVERAGE_S:g} s) with a known force on the body axis at two heights "
        "and standing on the 10° ramp. Eq. 15 cancels an experiment's wheel offset `dtheta` "
        "when the scalar estimate equals "
        "`tau* = dtheta M_g g l_g f2 / f1`; the scalar observer settles at `w . r`, with "
        "`r = -(A x + B tau_w)` the model's residual at rest and `w = D / (D^T D)`. The least-"
        "squares `w` over the experiments gives `D = w / (w . w)`:",
        "",
        _experiments_table(cal),
        "",
        f"Identified `D = {_vec(cal['D_identified'])}`; the closed form, `D = G v` with "
        "`v = W^-1 u / (u^T W^-1 u)`, `u = [1, 1 - M_g g l_g / f1] = "
        f"{_vec(cal['equivalent_pitch_row_u'])}`, is "
        f"`{_vec(cal['D_closed_form'])}`: {100 * cal['D_identified_rel_error']:.3f} % apart "
        "(docs/design.md derives it). With that `D` the scalar estimate of any constant "
        "disturbance `d` is its equivalent pitch torque `u . d`, and Eq. 15 applied to it is the "
        "exact static shift of `lqr_dob_ff_exact`: the two controllers are the same compensator.",
        "",
        "### Why D matters: the ablations",
        "",
        "Eq. 12-15 need the estimate to be the pitch torque that the lean must balance. A slope "
        "is a wheel-row disturbance; a `D` fitted to a hand force's acceleration signature "
        f"(`lqr_dob_ff_handforce`, `D = {_vec(cal['D_handforce'])}`, nearly `G [1, r_w/h]`) "
        "reports it as a large pitch disturbance, and Eq. 15 (gain `f1 / (M_g g l_g f2)` = "
        f"{gains[0] / (gl * gains[1]):.2f} rad/(N m)) shifts the reference metres uphill. "
        f"Eq. 3-4 read literally (`G [1, 1]` = {_vec(cal['D_analytic'])}) over-compensates too. "
        "The paper's method is exact only with the right `D`; its scale matters, not only its "
        "direction.",
    ]


def _experiments_table(cal: dict[str, Any]) -> str:
    """The identification's experiments: where the robot rested and what acted on it."""
    rw = cal["wheel_radius_m"]
    rows = [
        [
            f"{e['slope_deg']:.0f}° slope"
            if e["slope_deg"]
            else f"{e['force_n']:.0f} N at {e['height_m']:.1f} m",
            f"{e['wheel_offset_rad'] * rw:+.3f}",
            f"{math.degrees(e['state'][0]):+.2f}",
            f"{e['torque_nm']:+.2f}",
            _vec(e["true_d_nm"]),
        ]
        for e in cal["identification_experiments"]
    ]
    header = ["experiment", "wheel offset [m]", "lean [deg]", "wheel torque [N m]", "true d [N m]"]
    return markdown_table(header, rows)


def reproduction_markdown(r: dict[str, Any]) -> str:
    """The ``reproduction.md`` text for a result of
    :func:`wipcart.experiments.paper.reproduce.run`."""
    lines = [
        "# Reproduction of the paper on wipcart",
        "",
        "Generated by `wipcart reproduce` on the `-v2` ids with ideal sensing (the true "
        "state, no delay; the paper's setting), nominal parameters, seed 0. "
        f"Steady-state error = mean |e| over the last "
        f"{STEADY_WINDOW_S:g} s of the episode, after the reference has stopped.",
        "",
        *_table(r),
        "",
        *_gap(r),
        "",
        *_identification(r),
        "",
        *_calibration(r["calibration"]),
        "",
        *_controllers(r),
        "",
        *_detector(r["detector"]),
        "",
        *_sensing(r),
        "",
        *_margins(r),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in r["figures"]]
    return "\n".join(lines) + "\n"


def _calibration(cal: dict[str, Any]) -> list[str]:
    """The LQR weights, gains and closed-loop poles."""
    gains = cal["lqr_gains_f"]
    return [
        "## Calibration",
        "",
        f"- LQR weights Q = diag({', '.join(f'{q:.4g}' for q in cal['lqr_weights_q'])}), R = 1; "
        f"`q_theta` solved on the nominal linear model for a {CALIBRATION_ERROR_M:.2f} m "
        f"uncompensated {CALIBRATION_SLOPE_DEG:g}° error.",
        f"- Gains f = [{', '.join(f'{g:.3f}' for g in gains)}] (N m/rad, N m/rad, N m s/rad, "
        "N m s/rad); closed-loop poles "
        + ", ".join(f"{p[0]:.2f}{p[1]:+.2f}j" for p in cal["closed_loop_poles"])
        + " 1/s.",
    ]


def _controllers(r: dict[str, Any]) -> list[str]:
    """Every compared row on the ramp and the cart-on-ramp experiments."""
    ramp, cart = r["ramp"]["rows"], r["cart_ramp"]["rows"]
    return [
        "## Controllers on the two ramp experiments",
        "",
        markdown_table(
            [*ERROR_COLUMNS, "alarms (ramp/cart)"],
            [
                [f"`{name}`", *_errors(row, cart[name]), f"{row['alarms']}/{cart[name]['alarms']}"]
                for name, row in ramp.items()
            ],
        ),
    ]


def _detector(det: dict[str, Any]) -> list[str]:
    """The collision detector on bump episodes and on bump-free ones."""
    quiet = det["false_alarms_bump_free"]
    return [
        "## Sudden-force (collision) detector",
        "",
        f"Threshold {det['threshold_nm']:.0f} N m on the fast two-row estimate's departure from "
        f"its {det['baseline_time_s']:g} s low-pass, chosen on train-split episodes "
        '(docs/design.md, "The collision detector\'s threshold"); measured here on the '
        f"benchmark's test episodes. PushCartBump, {det['episodes']} episodes, "
        f"{det['bumps']} bumps: {det['detected']} detected "
        f"({100 * det['detection_rate']:.0f} %); of the {det['bumps_above_1_5x_threshold']} "
        f"bumps whose true generalised disturbance exceeded 1.5 x the threshold, "
        f"{100 * det['detection_rate_above_1_5x_threshold']:.0f} %. Latency median "
        f"{1000 * det['latency_median_s']:.0f} ms, max {1000 * det['latency_max_s']:.0f} ms. "
        f"Alarms not near any bump: {det['alarms_not_near_a_bump']}.",
        "",
        f"Bump-free test episodes ({det['episodes']} per scenario): alarms "
        + "; ".join(
            f"`{name}`: " + ", ".join(f"{k.split('/')[1]} {v}" for k, v in per.items())
            for name, per in quiet.items()
        )
        + "; peak statistic "
        + ", ".join(f"`{k}` {v:.1f} N m" for k, v in det["peak_statistic_bump_free_nm"].items())
        + ".",
    ]


def _sensing(r: dict[str, Any]) -> list[str]:
    """The rows and the detector again under -v2's default sensing (and 2x noise)."""
    rows = r["sensing"]["rows"]
    ramp, cart = rows["wipcart/RampTraverse-v2"], rows["wipcart/PushCartRamp-v2"]
    return [
        "## With -v2's default sensing",
        "",
        "The same nominal episodes with the robot's IMU, encoder and one period of delay "
        "(the env's Sensing section); ideal rows above.",
        "",
        markdown_table(
            ERROR_COLUMNS,
            [
                [f"`{name}`{_fell(row, cart[name])}", *_errors(row, cart[name])]
                for name, row in ramp.items()
            ],
        ),
        "",
        "The paper's controller's collision detector per sensing (same episodes as above):",
        "",
        markdown_table(
            DETECTOR_COLUMNS,
            [
                [
                    case,
                    f"{100 * d['detection_rate']:.0f} %",
                    f"{1000 * d['latency_median_s']:.0f} / {1000 * d['latency_max_s']:.0f} ms",
                    d["false_alarms_bump_free"],
                    d["alarms_not_near_a_bump"],
                    f"{d['peak_statistic_bump_free_nm']:.1f} N m",
                ]
                for case, d in r["sensing"]["detector"].items()
            ],
        ),
    ]


def _errors(ramp: dict[str, Any], cart: dict[str, Any]) -> list[str]:
    """A row's steady and RMS errors on the ramp and with the cart (:data:`ERROR_COLUMNS`)."""
    return [_m(e[k]) for e in (ramp, cart) for k in ("steady_error_m", "rms_error_m")]


def _fell(ramp: dict[str, Any], cart: dict[str, Any]) -> str:
    return " (fell)" if ramp["fell"] or cart["fell"] else ""


def _margins(r: dict[str, Any]) -> list[str]:
    """Gain and phase margins per compared row and delay."""
    delays = list(next(iter(r["margins"].values())))
    return [
        "## Loop margins",
        "",
        "At the plant input of the sampled loop on the nominal linear model, with the delay "
        "(periods of 10 ms), by `wipcart.baselines.margins` (python-control): gain margin = "
        "the smaller of how far the loop gain may rise or fall (dB), phase margin (deg); the "
        "true state is fed back (the IMU's filter is not in this linear loop). The -v2 "
        "robot runs with one period; the target for a deployable row: >= 6 dB and >= 30 deg, "
        "which the tuned rows (each cart scenario's own, searched by `wipcart tune` with it "
        "as a constraint) keep.",
        "",
        markdown_table(
            ["controller", *(f"delay {d}: GM / PM" for d in delays)],
            [
                [f"`{name}`", *(_margin(m) for m in per.values())]
                for name, per in r["margins"].items()
            ],
        ),
    ]


def _margin(m: dict[str, Any]) -> str:
    if not m["stable"]:
        return "unstable"
    return f"{m['gain_margin_db']:.1f} dB / {m['phase_margin_deg']:.0f}°"
