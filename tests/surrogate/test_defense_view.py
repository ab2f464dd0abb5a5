"""The defence view (`surrogate.defense_view`): its sums give the same least squares as NumPy's
on the raw positions, whichever order the opponents come in, and pool over episodes."""

import numpy as np
import pytest

from otlpp_jax import task
from surrogate import defense_view, fidelity

F = task.FEATURE_INDEX


def _features(ball, goalie, defender, goalie_first):
    """24-feature rows with these positions (metres), the opponents in either order."""
    rows = np.zeros((len(ball), task.NUM_HFO_FEATURES), np.float32)
    first = np.where(goalie_first[:, None], goalie, defender)
    second = np.where(goalie_first[:, None], defender, goalie)
    for name, xy in (("ball", ball), ("opponent1", first), ("opponent2", second)):
        rows[:, F[f"{name}_x"]] = task.normalize(xy[:, 0], *task.X_RANGE)
        rows[:, F[f"{name}_y"]] = task.normalize(xy[:, 1], *task.Y_RANGE)
    rows[:, F["opponent1_uniform_number"]] = np.where(goalie_first, 1.0, 2.0)
    rows[:, F["opponent2_uniform_number"]] = np.where(goalie_first, 2.0, 1.0)
    return rows


def _positions(rng, n):
    ball = np.stack([rng.uniform(0, 50, n), rng.uniform(-30, 30, n)], -1)
    goalie = np.stack([50 - 0.05 * ball[:, 0], 0.2 * ball[:, 1]], -1) + rng.normal(0, 0.5, (n, 2))
    defender = np.stack([29 + 0.28 * ball[:, 0], 0.23 * ball[:, 1]], -1) + rng.normal(0, 2, (n, 2))
    return ball, goalie, defender


def test_the_formation_is_numpys_least_squares_whichever_opponent_comes_first():
    rng = np.random.default_rng(0)
    ball, goalie, defender = _positions(rng, 1500)
    order = rng.random(1500) < 0.5
    fits, count = defense_view.formation(
        defense_view.episode_sums(_features(ball, goalie, defender, order))
    )
    assert count == 1500  # two chunks of MAX_EPISODE_STEPS: the padding counts nothing
    design = np.column_stack([np.ones(1500), ball])
    for player, truth in (("goalie", goalie), ("defender", defender)):
        coefficients, sd = fits[player]
        expected, residual, *_ = np.linalg.lstsq(design, truth, rcond=None)
        np.testing.assert_allclose(coefficients, expected.T, atol=2e-3)
        np.testing.assert_allclose(sd, np.sqrt(residual / 1500), rtol=1e-3)


def test_episode_sums_pool():
    """Two episodes' sums add up to the sums of both played as one."""
    rng = np.random.default_rng(1)
    rows = _features(*_positions(rng, 300), rng.random(300) < 0.5)
    apart = np.add(defense_view.episode_sums(rows[:120]), defense_view.episode_sums(rows[120:]))
    np.testing.assert_allclose(
        apart, defense_view.episode_sums(rows), rtol=1e-5, atol=1e-2
    )  # float32 sums


def test_too_few_steps_are_refused():
    rows = _features(*_positions(np.random.default_rng(2), 3), np.ones(3, bool))
    with pytest.raises(ValueError, match="3 steps in the defence view; need 6"):
        defense_view.formation(defense_view.episode_sums(rows))


def _cell_sums(rng, defender_shift):
    ball, goalie, defender = _positions(rng, 400)
    rows = _features(ball, goalie, defender + defender_shift, rng.random(400) < 0.5)
    return defense_view.episode_sums(rows)


def test_the_report_reads_the_formations_at_the_ball_positions():
    """fidelity.defense_report: a defender 3 m deeper in the source shows 3 m deeper at
    each reading; a reference without the view says so."""
    rng = np.random.default_rng(4)
    real = {"noop": {"defense_view": _cell_sums(rng, 0.0)}}
    moved = {("base", "noop"): {"defense_view": _cell_sums(rng, np.array([3.0, 0.0]))}}
    text = fidelity.defense_report({"cells": {"base": real}}, {"moved": moved})
    real_row, moved_row = (line for line in text.splitlines() if line.startswith("| base |"))
    at = np.column_stack([np.ones(3), defense_view.READ_AT])
    for row, shift in ((real_row, 0.0), (moved_row, 3.0)):
        cells = row.split(" | ")[2:]
        defender = [tuple(map(float, c.strip(" |()").split(", "))) for c in cells[3:]]
        expected = at @ np.array([[29.0, 0.28, 0.0], [0.0, 0.0, 0.23]]).T + [shift, 0.0]
        np.testing.assert_allclose(defender, expected, atol=0.6)  # noise: sd 2 m, 400 steps
    assert "no defence view" in fidelity.defense_report({"cells": {"base": {"noop": {}}}}, {})
