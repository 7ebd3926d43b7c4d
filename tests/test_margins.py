"""The sampled loop's margins: gain limits are stability boundaries, a delay costs phase
at the crossover frequency and nothing else."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import wipcart  # noqa: F401 - registers the ids
from wipcart.baselines import margins as M
from wipcart.calibration.factory import controller


@pytest.fixture(scope="module", params=["lqr", "lqr_dob_ff"])
def paper_row(request):
    return controller(request.param, gym.make("wipcart/PushCartRamp-v2"))


def test_the_gain_limits_are_where_a_closed_loop_pole_crosses_the_unit_circle(paper_row):
    m = M.margins(paper_row, delay_steps=1)
    assert m["stable"]
    loop = M.loop_transfer(paper_row, 1)
    for db, sign in ((m["gain_up_db"], 1.0), (m["gain_down_db"], -1.0)):
        limit = 10.0 ** (sign * db / 20.0)
        assert M._stable(loop, limit * (1.0 - sign * 1e-3))
        assert not M._stable(loop, limit * (1.0 + sign * 1e-3))


def test_each_period_of_delay_costs_the_crossover_frequency_times_dt_of_phase(paper_row):
    # A delay leaves the loop's gain alone, so the crossover stays where it is and the
    # phase margin falls by the same omega_c dt per period: equal steps.
    pm = [M.margins(paper_row, d)["phase_margin_deg"] for d in (0, 1, 2)]
    step = pm[0] - pm[1]
    assert pm[1] - pm[2] == pytest.approx(step, abs=0.02)
    omega_c = math.radians(step) / paper_row.dt
    # The crossover of a loop this stiff lies between 1 and the Nyquist frequency.
    assert 1.0 < omega_c < math.pi / paper_row.dt


def test_a_delay_beyond_the_margin_leaves_an_unstable_loop_without_margins(paper_row):
    m = M.margins(paper_row, delay_steps=12)
    assert not m["stable"]
    assert m["gain_margin_db"] == 0.0 and m["phase_margin_deg"] == 0.0


def test_without_an_observer_the_controller_is_its_state_feedback():
    c = controller("lqr", gym.make("wipcart/PullCart-v2"))
    system = M.controller_system(c)
    np.testing.assert_allclose(np.asarray(system.D).ravel(), c.gains, rtol=0, atol=0)
    assert system.nstates == 0


def test_without_delay_the_gain_limits_are_the_state_feedback_s_closed_form():
    # Static feedback, no delay: the closed loop is Ad + k Bd F, so the gain limits are
    # where its spectral radius crosses 1, found here by its own bisection on eig().
    c = controller("lqr", gym.make("wipcart/PullCart-v2"))
    ad, bd, _ = c.model.discretize(c.dt)
    f = np.asarray(c.gains).reshape(1, 4)

    def radius(k):
        return np.max(np.abs(np.linalg.eigvals(ad + k * bd @ f)))

    def crossing(inside, outside):
        for _ in range(60):
            mid = math.sqrt(inside * outside)
            inside, outside = (mid, outside) if radius(mid) < 1 else (inside, mid)
        return inside

    m = M.margins(c, delay_steps=0)
    assert m["gain_down_db"] == pytest.approx(-20 * math.log10(crossing(1.0, 0.01)), abs=1e-6)
    assert m["gain_up_db"] == pytest.approx(20 * math.log10(crossing(1.0, 100.0)), abs=1e-6)


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_an_impossible_delay_is_refused(bad):
    c = controller("lqr", gym.make("wipcart/PullCart-v2"))
    with pytest.raises(ValueError, match="delay_steps must be a whole number"):
        M.margins(c, bad)
