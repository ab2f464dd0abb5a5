"""The fit (`surrogate.fit`): candidates map to the parameters they name, the loss is zero at
the reference and smaller at the truth a synthetic reference was made from, and the committed
fit file is what the surrogate plays."""

import itertools
import json

import jax
import numpy as np
import pytest

from surrogate import (
    actions,
    calibration,
    defense,
    defense_view,
    fidelity,
    fit,
    fitted,
    styles,
    team_view,
)
from surrogate.env import EnvParams

TEAMMATE, POLICY = "base", "scripted"


def test_designed_values_round_trip():
    values = fit.physical(fit.designed_values())
    for group, field in fit.FITTED:
        designed = getattr(fit.GROUPS[group][0], field)
        low, high = fit.bounds(group, field)
        assert values[group][field] == pytest.approx(np.clip(designed, low, high), abs=1e-9)


def test_env_params_put_each_candidate_value_in_its_field():
    candidates = np.random.default_rng(0).uniform(size=(3, len(fit.FITTED)))
    params = fit.env_params(candidates, "helios")
    groups = {"helios": params.style, "defense": params.defense, "actions": params.agent}
    for i, (group, field) in enumerate(fit.FITTED):
        low, high = fit.bounds(group, field)
        if group == "agent2d":  # base's counterpart: not in helios' params
            continue
        np.testing.assert_allclose(
            getattr(groups[group], field),
            low + candidates[:, i] * (high - low),
            rtol=1e-6,
            atol=1e-5 * (high - low),  # float32 near zero
        )
    free = [f for f in styles.FIELDS if ("helios", f) not in fit.FITTED]
    for field in free:
        np.testing.assert_allclose(
            params.style.__getattribute__(field),
            getattr(styles.DESIGNED_STYLES["helios"], field),
            rtol=1e-6,
        )


def _reference_from(row):
    cell = {k: row[k] for k in (*fidelity.OUTCOMES, "cycles", "team_view", "defense_view")}
    cell["end_zones"] = {o: [c / row["episodes"] for c in z] for o, z in row["end_zones"].items()}
    return {"meta": {}, "cells": {TEAMMATE: {POLICY: {**cell, "held_out": False}}}}


def test_loss_is_zero_at_the_reference_and_lower_at_the_truth():
    truth = fit.designed_values().copy()
    truth[fit.FITTED.index(("defense", "press_cycles"))] = 0.9
    truth[fit.FITTED.index(("actions", "dribble_safety"))] = 0.9
    key = jax.random.key(3)
    probe = {"meta": {}, "cells": {TEAMMATE: {POLICY: {"held_out": False}}}}
    made = fit.measure(truth[None], probe, 400, key)[(TEAMMATE, POLICY)][0]
    reference = _reference_from(made)
    assert fit.cell_loss(reference["cells"][TEAMMATE][POLICY], made) == pytest.approx(0, abs=1e-9)
    candidates = np.stack([fit.designed_values(), truth])
    losses = fit.losses(fit.measure(candidates, reference, 400, jax.random.key(4)), reference)
    assert losses[1] < losses[0], losses


def test_formation_fixed_point_recovers_known_formations():
    """A synthetic reference played with a known agent2d formation and a known defence: on
    fresh episodes, the fitted formations' measured least squares land on the reference's,
    much nearer than where the iteration started (the reference's coefficients taken as the
    targets)."""
    truth = {
        "agent2d": {
            "support_depth": 2.0,
            "support_follow": 0.5,
            "support_offset": -4.0,
            "support_drift": -0.25,
            "support_spread": 0.7,
            "support_width": 0.0,
        },
        "defense": {
            "block_depth": 30.0,
            "block_follow": 0.25,
            "block_offset": 3.0,
            "block_spread": 0.3,
            "goalie_line_x": 48.5,
        },
    }
    probe = {"meta": {}, "cells": {TEAMMATE: {POLICY: {"held_out": False}}}}
    made = fit.measure(fit.designed_values(), probe, 200, jax.random.key(5), formations=truth)
    reference = _reference_from(made[(TEAMMATE, POLICY)][0])
    formations, history = fit.fit_formations(
        reference, fit.designed_values(), 200, 6, jax.random.key(6), progress=False
    )
    assert set(formations) == {"agent2d", "defense"}
    assert formations["agent2d"]["support_width"] == 0.0
    # 400 fresh episodes: the teammate stops short of its position by up to a tenth of the
    # ball's distance (Body_GoToPoint's dist_thr), so where it stands varies with its path and
    # 200 episodes measure a gain to within about 0.03.
    check = fit.measure(
        fit.designed_values(), reference, 400, jax.random.key(7), formations=formations
    )
    check = {cell: per[0] for cell, per in check.items()}
    for group, (constants, gains, gain_tolerance) in {
        "agent2d": ([0, 2], [1, 3, 4], 0.06),
        "defense": ([0, 2, 4], [1, 3], 0.1),
    }.items():
        first = next(h for h in history if h["group"] == group)
        want, start = np.array(first["real"]), np.array(first["measured"])
        _, view, coefficients, centre_of = fit.formation_readers(reference)[group]
        centre = centre_of([reference["cells"][TEAMMATE][POLICY][view]])
        got = fit.centred_formation(
            coefficients([check[(TEAMMATE, POLICY)][view]]), fit.FORMATION_GROUPS[group], centre
        )
        assert np.abs(got - want)[gains].max() < gain_tolerance, (group, got, want)
        assert np.abs(got - want)[constants].max() < 1.0, (group, got, want)
        assert np.abs(start - want).max() > 1.5 * np.abs(got - want).max(), (group, start, got)


def test_centred_formation_values_invert_each_other():
    """formation_values undoes centred_formation for a formation with exactly the fitted
    fields' terms (the others zero), for the teammate's fields and the defence's."""
    centre = np.array([27.0, -1.5])
    for fields in (fit.FORMATION_FIELDS, fit.DEFENSE_FORMATION_FIELDS):
        values = np.random.default_rng(len(fields)).uniform(0.1, 5.0, len(fields))
        players = {player for player, _, _ in fields}
        coefficients = {p: np.zeros((len(fit.AXES), len(fit.FORMATION_INPUTS))) for p in players}
        for (player, axis, term), value in zip(fields, values, strict=True):
            coefficients[player][fit.AXES.index(axis), fit.FORMATION_INPUTS.index(term)] = value
        centred = fit.centred_formation(coefficients, fields, centre)
        np.testing.assert_allclose(fit.formation_values(centred, fields, centre), values)
        for (player, axis, term), value in zip(fields, centred, strict=True):
            row = coefficients[player][fit.AXES.index(axis)]
            if term == "constant":  # the formation's value with the ball at the centre
                assert value == pytest.approx(row[0] + row[1:] @ centre)


def test_committed_fit_is_what_the_surrogate_plays():
    values = fitted.values()
    assert set(values) <= set(fit.GROUPS)
    for name in fidelity.COUNTERPARTS.values():
        for field, value in values.get(name, {}).items():
            assert getattr(styles.STYLES[name], field) == value
    for field, value in values.get("defense", {}).items():
        assert getattr(defense.FITTED_DEFENSE, field) == value
    for field, value in values.get("actions", {}).items():
        assert getattr(actions.FITTED_ACTIONS, field) == value
    for name in set(styles.STYLES) - set(fidelity.COUNTERPARTS.values()):
        assert styles.STYLES[name] == styles.DESIGNED_STYLES[name]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--formation-iterations", "-1"], "--formation-iterations must be >= 0, got -1"),
        (["--generations", "-2"], "--generations must be >= 0, got -2"),
        (["--episodes", "0"], "--episodes must be positive, got 0"),
        (["--scan", "helios.shot_range"], "--scan: unknown field helios.shot_range; valid: "),
        (["--scan", "helios.shot_safety", "--scan-points", "1"], "--scan-points must be >= 2"),
        (["--check-seeds", "0"], "--check-seeds must be positive, got 0"),
        (["--start", "fit14"], "--start: unknown start 'fit14'; valid: designed, shipped or"),
        (["--set", "helios.self_pass_distance"], "--set takes GROUP.FIELD=VALUE with a number"),
        (["--set", "helios.self_pass_distance=far"], "got 'helios.self_pass_distance=far'"),
        (["--set", "helios.hold_power=40"], "--set: unknown field helios.hold_power; valid: "),
        (
            ["--set", "helios.self_pass_distance=30"],
            "--set: helios.self_pass_distance=30.0 is outside its box [0.0, 25.0]",
        ),
        (["--check-episodes", "3", "--check-seeds", "4"], "--check-seeds 4 is more than"),
        (["--hold", "defence"], "--hold: unknown field or group defence; valid: agent2d, "),
        (["--hold", "aut"], "--hold: unknown field or group aut"),
        (["--identification-weight", "-1"], "--identification-weight must be >= 0, got -1.0"),
        (["--sigma", "0"], "--sigma must be positive, got 0.0"),
        (["--learning-rate", "nan"], "--learning-rate must be positive, got nan"),
        (
            ["--hold", "defense", "--scan", "defense.press_cycles"],
            "--hold and --scan both name defense.press_cycles",
        ),
    ],
)
def test_bad_fit_arguments_fail_before_any_play(args, message, tmp_path, monkeypatch):
    from otlpp_jax import cli

    def forbidden(*args, **kwargs):
        raise AssertionError("played before rejecting bad input")

    monkeypatch.setattr(fit, "run", forbidden)
    with pytest.raises(SystemExit) as error:
        cli.main(["fit", "--out", str(tmp_path / "fit.json"), *args])
    assert message in str(error.value)
    assert not (tmp_path / "fit.json").exists()


def test_the_scan_finds_the_grid_minimum_of_a_separable_loss():
    """On a loss that is a sum over fields, scanning two fields lands on the grid point a
    brute-force search over both grids finds; a field whose current value beats every grid
    point keeps it."""
    names = ["helios.shot_safety", "helios.shoot_range", "defense.press_cycles"]
    index = [fit.field_names().index(name) for name in names]
    want = np.array([0.3, 0.8, 0.43])  # press_cycles: its start, off the grid, is best

    def loss_of(candidates):
        return np.sum((candidates[:, index] - want) ** 2, axis=1)

    start = fit.designed_values()
    start[index[2]] = want[2]
    values, history = fit.scan(start, names, 5, loss_of, progress=False)
    grid = np.linspace(0.0, 1.0, 5)
    brute = min(
        itertools.product(grid, grid), key=lambda p: (p[0] - want[0]) ** 2 + (p[1] - want[1]) ** 2
    )
    np.testing.assert_allclose(values[index[:2]], brute)
    assert values[index[2]] == want[2]
    untouched = np.delete(np.arange(len(start)), index)
    np.testing.assert_array_equal(values[untouched], start[untouched])
    assert [h["field"] for h in history] == names and all(len(h["losses"]) == 6 for h in history)


def test_held_fields_stay_where_the_search_starts_and_the_rest_descend(monkeypatch):
    """search with `held` (here a group, as `--hold defense` gives it): the held coordinates
    end exactly at their start, the others move toward the minimum of a quadratic loss
    standing in for the measured one (the measurement is faked: this tests the search). The
    search works in float32."""
    held = fit.expand_fields(["defense", "helios.shot_safety"])
    assert held == ["helios.shot_safety"] + [f"defense.{f}" for f in fit.FITTED_DEFENSE_FIELDS]
    want = np.full(len(fit.FITTED), 0.5)
    monkeypatch.setattr(fit, "measure", lambda candidates, *args, **kwargs: candidates)
    monkeypatch.setattr(
        fit, "losses", lambda candidates, reference: np.sum((candidates - want) ** 2, axis=1)
    )
    start = np.full(len(fit.FITTED), 0.1)
    values, _ = fit.search(
        None, 30, 8, 1, progress=False, start=start, held=held, identification_weight=0
    )
    is_held = np.array([name in held for name in fit.field_names()])
    np.testing.assert_array_equal(values[is_held], start.astype(np.float32)[is_held])
    assert np.mean(np.abs(values[~is_held] - 0.5)) < 0.4 / 2


def _check_row(goal, cycles=100.0):
    return {
        "goal": goal,
        "captured": 0.8 - goal,
        "out_of_bounds": 0.1,
        "out_of_time": 0.1,
        "episodes": 400,
        "cycles": cycles,
        "steps": cycles,
    }


_REAL = {**_check_row(0.5), "held_out": False}
_HELD_OUT = {**_REAL, "held_out": True}
_REFERENCE = {
    "meta": {},
    "cells": {"base": {"noop": _REAL, "scripted": _REAL, "chaser": _HELD_OUT}},
}


def _fit_file(
    designed, fitted_, loss_designed=10.0, loss_fitted=5.0, held_out_by_seed=None, shipped=None
):
    """A fit file whose check has these goal fractions for noop, scripted and (held out)
    chaser, designed and fitted, and with `shipped` (goal fractions, loss) the shipped fit's."""
    check = {
        f"base/{policy}": {"designed": _check_row(d), "fitted": _check_row(f)}
        for policy, d, f in zip(("noop", "scripted", "chaser"), designed, fitted_, strict=True)
    }
    loss = {"designed": loss_designed, "fitted": loss_fitted}
    if shipped is not None:
        goals, loss["shipped"] = shipped
        for policy, goal in zip(("noop", "scripted", "chaser"), goals, strict=True):
            check[f"base/{policy}"]["shipped"] = _check_row(goal)
    if held_out_by_seed is not None:
        loss["held_out_by_seed"] = held_out_by_seed
    return {"meta": {"loss": loss}, "check": check, "candidate": {"agent2d": {"x": 1.0}}}


def test_a_candidate_is_kept_only_if_it_is_better_everywhere_the_check_looks():
    """decide: a lower loss is rejected if it meets the targets in fewer cells, or if it
    raises the loss of the cells held out of the fit."""
    reference, fit_file, held_out = _REFERENCE, _fit_file, _HELD_OUT
    better = fit.decide(fit_file((0.5, 0.3, 0.4), (0.5, 0.52, 0.45)), reference)
    assert better["accepted"] and better["values"] == {"agent2d": {"x": 1.0}}
    summary = better["meta"]["check_summary"]
    assert (summary["designed"]["cells_met"], summary["fitted"]["cells_met"]) == (1, 3)
    assert summary["fitted"]["held_out_loss"] == pytest.approx(
        fit.outcome_loss(held_out, _check_row(0.45))
    )
    fewer_met = fit.decide(fit_file((0.5, 0.52, 0.4), (0.3, 0.44, 0.4)), reference)
    assert not fewer_met["accepted"] and fewer_met["values"] == {}
    held_out_worse = fit.decide(fit_file((0.5, 0.3, 0.45), (0.5, 0.52, 0.35)), reference)
    assert not held_out_worse["accepted"]
    higher = fit.decide(fit_file((0.5, 0.3, 0.4), (0.5, 0.5, 0.45), 5.0, 10.0), reference)
    assert not higher["accepted"]


def test_a_candidate_must_also_beat_the_shipped_fit():
    """decide against the shipped fit too: a candidate better than the designed values is
    rejected when the shipped fit has the lower loss, or when the held-out cells do worse
    than with the shipped fit; with no shipped rows only the designed values count."""
    pooled = ((0.5, 0.3, 0.4), (0.5, 0.52, 0.45))
    assert fit.decide(_fit_file(*pooled), _REFERENCE)["accepted"]
    beats_shipped = fit.decide(_fit_file(*pooled, shipped=((0.5, 0.3, 0.4), 8.0)), _REFERENCE)
    assert beats_shipped["accepted"]
    lower_shipped = fit.decide(_fit_file(*pooled, shipped=((0.5, 0.52, 0.45), 4.0)), _REFERENCE)
    assert not lower_shipped["accepted"] and lower_shipped["values"] == {}
    held_out_shipped = fit.decide(_fit_file(*pooled, shipped=((0.5, 0.52, 0.5), 6.0)), _REFERENCE)
    assert not held_out_shipped["accepted"]
    change = held_out_shipped["meta"]["check_summary"]["held_out_change_from_shipped"]
    assert change["mean"] == pytest.approx(
        fit.outcome_loss(_HELD_OUT, _check_row(0.45)) - fit.outcome_loss(_HELD_OUT, _check_row(0.5))
    )


def test_a_candidate_that_identifies_a_real_teammate_less_often_is_rejected():
    """decide with identification shares in the fit file (`fit.identification_shares`): a
    candidate better on every outcome check is rejected when it identifies a real teammate
    less often than the shipped fit does, and kept when it identifies each as often or more."""
    fit_file = _fit_file((0.5, 0.3, 0.4), (0.5, 0.52, 0.45), shipped=((0.5, 0.3, 0.4), 8.0))
    assert fit.decide(fit_file, _REFERENCE)["accepted"]
    baseline = {"designed": {"base": 0.5, "helios": 0.0}, "shipped": {"base": 1.0, "helios": 0.0}}
    for fitted_shares, accepted in (
        ({"base": 0.375, "helios": 0.75}, False),
        ({"base": 1.0, "helios": 0.0}, True),
        ({"base": 1.0, "helios": 0.25}, True),
    ):
        fit_file["meta"]["identification"] = {**baseline, "fitted": fitted_shares}
        assert fit.decide(fit_file, _REFERENCE)["accepted"] == accepted, fitted_shares


def test_identification_loss_counts_each_run_short_of_the_margin(monkeypatch):
    """identification_losses over `identification.margins`' runs (faked here: this tests the
    loss): 0 for a run at least MARGIN_TOLERANCE ahead, 1 for a tie, growing quadratically
    behind, averaged over every real run; `objective` adds it at its weight, and at weight 0
    never measures it."""
    tolerance = fit.MARGIN_TOLERANCE
    fake = {
        ("base", "scripted"): np.array([[tolerance, 0.0], [2 * tolerance, -tolerance]]),
        ("helios", "passer"): np.array([[0.5 * tolerance], [tolerance]]),
    }
    monkeypatch.setattr(fit.identification, "margins", lambda cells, key, worlds: fake)
    values = np.stack([fit.designed_values()] * 2)
    losses = fit.identification_losses(values, None, jax.random.key(0))
    np.testing.assert_allclose(losses, [(0 + 1 + 0.25) / 3, (0 + 4 + 0) / 3])
    monkeypatch.setattr(fit, "measure", lambda candidates, *args, **kwargs: candidates)
    monkeypatch.setattr(fit, "losses", lambda rows, reference: np.array([10.0, 20.0]))
    total = fit.objective(values, None, 1, jax.random.key(0), None, 2.0)
    np.testing.assert_allclose(total, [10.0 + 2 * 1.25 / 3, 20.0 + 2 * 4 / 3])

    def forbidden(*args):
        raise AssertionError("measured identification at weight 0")

    monkeypatch.setattr(fit.identification, "margins", forbidden)
    np.testing.assert_allclose(fit.objective(values, None, 1, jax.random.key(0), None, 0), [10, 20])


def test_identification_worlds_of_the_shipped_fit_are_the_surrogates():
    """The worlds `identification_shares` plays for the shipped fit's values are the ones
    the surrogate plays now: each style's default EnvParams, leaf for leaf."""
    worlds = fit.identification_worlds(*fit.shipped())
    assert set(worlds) == set(styles.STYLES)
    for name, world in worlds.items():
        default = EnvParams(style=styles.STYLES[name])
        assert jax.tree.structure(world) == jax.tree.structure(default), name
        for got, want in zip(jax.tree.leaves(world), jax.tree.leaves(default), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6, err_msg=name)


def test_a_rejected_fit_never_replaces_an_accepted_fit_file(tmp_path):
    """written_path: a rejected fit goes beside an accepted fit file (NAME.rejected.json),
    so the surrogate keeps playing it; an accepted one, or one with no accepted file to keep,
    goes where asked."""
    path = tmp_path / "fitted.json"
    rejected, accepted = {"accepted": False}, {"accepted": True}
    assert fit.written_path(rejected, path) == path
    path.write_text(json.dumps(accepted))
    assert fit.written_path(rejected, path) == tmp_path / "fitted.rejected.json"
    assert fit.written_path(accepted, path) == path
    path.write_text(json.dumps(rejected))
    assert fit.written_path(rejected, path) == path


def test_unit_values_invert_physical_and_the_shipped_fit_reads_the_fit_file():
    """unit_values(physical(u)) is u; `shipped` gives the committed fit's values and its
    formations (as `fitted.values` holds them)."""
    u = np.random.default_rng(0).uniform(size=len(fit.FITTED))
    np.testing.assert_allclose(fit.unit_values(fit.physical(u)), u, atol=1e-12)
    values, formations = fit.shipped()
    groups = fitted.values()
    for group, fields in fit.physical(values).items():
        for field, value in fields.items():
            low, high = fit.bounds(group, field)
            want = groups.get(group, {}).get(field, getattr(fit.GROUPS[group][0], field))
            assert value == pytest.approx(np.clip(want, low, high)), (group, field)
    for style, fields in formations.items():
        assert set(fields) <= set(fit.FORMATION_GROUPS[style].values()) | set(fit.STYLE_SIDE)
        assert all(groups[style][f] == v for f, v in fields.items())
    # The shipped fit's candidate is the surrogate as it plays (its styles' side term too).
    for teammate, name in fidelity.COUNTERPARTS.items():
        style = fit.env_params(values[None], teammate, formations).style
        for field in styles.FIELDS:
            assert np.asarray(getattr(style, field))[0] == pytest.approx(
                getattr(styles.STYLES[name], field), rel=1e-5, abs=1e-6
            ), (name, field)


def test_the_held_out_gate_allows_one_standard_error_over_the_check_seeds():
    """decide with a check over several seeds: a held-out rise within one standard error of
    the seeds' changes is accepted, a larger one rejected (the SE computed here by hand)."""
    designed = [10.0, 14.0, 9.0, 12.0]
    noisy = [12.0, 12.0, 11.5, 11.0]  # changes +2, -2, +2.5, -1: mean .375, SE 1.11
    changes = np.subtract(noisy, designed)
    se = np.sqrt(np.sum((changes - changes.mean()) ** 2) / 3 / 4)
    worse = list(np.add(noisy, 2 * se))  # the same spread, shifted up by 2 SE
    # The pooled check alone would reject both: its held-out cell is worse after the fit.
    pooled = ((0.5, 0.3, 0.45), (0.5, 0.52, 0.4))
    within = fit.decide(
        _fit_file(*pooled, held_out_by_seed={"designed": designed, "fitted": noisy}), _REFERENCE
    )
    change = within["meta"]["check_summary"]["held_out_change"]
    assert change["seeds"] == 4
    assert change["mean"] == pytest.approx(changes.mean())
    assert change["standard_error"] == pytest.approx(se)
    assert within["accepted"]
    beyond = fit.decide(
        _fit_file(*pooled, held_out_by_seed={"designed": designed, "fitted": worse}), _REFERENCE
    )
    assert beyond["meta"]["check_summary"]["held_out_change"]["mean"] > se
    assert not beyond["accepted"] and beyond["values"] == {}
    assert not fit.decide(_fit_file(*pooled), _REFERENCE)["accepted"]


def test_pooling_check_rows_is_playing_their_episodes_as_one():
    """calibration.pool of two rows: episode-weighted fractions and lengths, summed counts."""
    rows = [
        {
            **_check_row(0.5, 90.0),
            "episodes": 100,
            "team_view": [1.0, 2.0],
            "defense_view": [1.0],
            "actions": [3, 0],
            "end_zones": {o: [1, 0] for o in fit.OUTCOMES},
        },
        {
            **_check_row(0.2, 120.0),
            "episodes": 300,
            "team_view": [4.0, 0.5],
            "defense_view": [2.0],
            "actions": [1, 2],
            "end_zones": {o: [0, 2] for o in fit.OUTCOMES},
        },
    ]
    pooled = calibration.pool(rows)
    assert pooled["episodes"] == 400
    assert pooled["goal"] == pytest.approx((0.5 * 100 + 0.2 * 300) / 400)
    assert pooled["captured"] == pytest.approx((0.3 * 100 + 0.6 * 300) / 400)
    assert pooled["cycles"] == pytest.approx((90 * 100 + 120 * 300) / 400)
    assert pooled["team_view"] == [5.0, 2.5] and pooled["actions"] == [4, 2]
    assert pooled["defense_view"] == [3.0]
    assert pooled["end_zones"]["goal"] == [1, 2]


def _defence_sums(goalie_shift=(0.0, 0.0), defender_shift=(0.0, 0.0)):
    """Defence-view sums of a grid of ball positions, the goalie and the defender at a fixed
    formation moved by these shifts (metres)."""
    ball = np.array([(x, y) for x in range(0, 50, 5) for y in range(-30, 31, 10)], float)
    goalie = np.column_stack([50 - 0.05 * ball[:, 0], 0.2 * ball[:, 1]]) + goalie_shift
    defender = np.column_stack([29 + 0.28 * ball[:, 0], 0.23 * ball[:, 1]]) + defender_shift
    z = np.column_stack([np.ones(len(ball)), ball, goalie, defender])
    return (z[:, :, None] * z[:, None, :]).sum(0).ravel()


def test_defence_residuals_measure_where_the_defenders_stand():
    """Zero where the formations agree; a defender 2 m deeper is one tolerance at every
    reading (VIEW_CAP's tanh), and only on its own x."""
    same = fit.defense_residuals(_defence_sums(), _defence_sums())
    np.testing.assert_allclose(same, 0.0, atol=1e-6)
    deeper = fit.defense_residuals(_defence_sums(), _defence_sums(defender_shift=(2.0, 0.0)))
    residuals = deeper.reshape(len(defense_view.PLAYERS), len(defense_view.READ_AT), 2)
    np.testing.assert_allclose(residuals[1, :, 0], fit.VIEW_CAP * np.tanh(1 / fit.VIEW_CAP))
    np.testing.assert_allclose(residuals[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(residuals[1, :, 1], 0.0, atol=1e-6)


def test_the_cell_loss_counts_the_defence_only_where_the_reference_has_it():
    empty_view = [0.0] * team_view.NUM_TERMS  # no transitions: no team-view residual
    real = {**_check_row(0.5), "team_view": empty_view}
    real_view, moved = _defence_sums(), _defence_sums(defender_shift=(4.0, 0.0))
    measured = {**_check_row(0.45), "team_view": empty_view, "defense_view": moved}
    without = fit.outcome_loss(real, measured)
    assert without > 0
    assert fit.cell_loss(real, measured) == pytest.approx(without)
    residuals = fit.defense_residuals(real_view, moved)
    assert fit.cell_loss({**real, "defense_view": real_view}, measured) == pytest.approx(
        without + fit.VIEW_WEIGHT * np.mean(residuals**2)
    )


def test_the_cell_loss_counts_where_episodes_end_where_the_reference_has_it():
    """Captures moved from midfield to the goal, every outcome fraction the same: only the
    end zones see it (each share off by 0.1, two tolerances, in two zones)."""
    empty_view = [0.0] * team_view.NUM_TERMS
    real = {**_check_row(0.5), "team_view": empty_view}
    zones = {"goal": [0, 0, 0, 200], "out_of_bounds": [40, 0, 0, 0], "out_of_time": [40, 0, 0, 0]}
    measured = {**real, "end_zones": {**zones, "captured": [0, 60, 0, 60]}}
    real_counts = {**zones, "captured": [40, 60, 0, 20]}
    real_zones = {o: [c / 400 for c in z] for o, z in real_counts.items()}
    assert fit.cell_loss(real, measured) == pytest.approx(0.0)
    residuals = fit.end_zone_residuals({**real, "end_zones": real_zones}, measured)
    want = np.zeros(len(fidelity.OUTCOMES) * 4)
    want[[4, 7]] = [-2.0, 2.0]  # captured (the second outcome) at x < 30 and at x >= 47
    np.testing.assert_allclose(residuals, want, atol=1e-9)
    assert fit.cell_loss({**real, "end_zones": real_zones}, measured) == pytest.approx(
        fit.ZONE_WEIGHT * 8.0
    )


def test_no_formation_iterations_keep_the_starts_formations_unplayed(monkeypatch):
    """With 0 iterations the fit plays the formations it starts from (the shipped fit's, or
    the designed ones), without measuring; with some, the fixed point's."""

    def forbidden(*args, **kwargs):
        raise AssertionError("measured formations for 0 iterations")

    monkeypatch.setattr(fit, "fit_formations", forbidden)
    assert fit.start_formations("shipped", None, None, 64, 0, None) == (fit.shipped()[1], [])
    assert fit.start_formations("designed", None, None, 64, 0, None) == ({}, [])
    assert (
        fit.shipped()[1]["agent2d"]["support_depth"]
        != styles.DESIGNED_STYLES["agent2d"].support_depth
    )
    monkeypatch.setattr(fit, "fit_formations", lambda *args: ({"fixed": args[3]}, ["point"]))
    assert fit.start_formations("shipped", None, None, 64, 2, None) == ({"fixed": 2}, ["point"])


def test_the_search_may_start_from_the_shipped_fit(tmp_path, monkeypatch):
    """`otlpp fit --start shipped` hands the start to `fit.run`, whose values are the shipped
    fit's (`start_values`), the identification weight and the search's step (SIGMA,
    LEARNING_RATE and IDENTIFICATION_WEIGHT unless given); an unknown start is refused by
    name."""
    from otlpp_jax import cli

    seen = []
    monkeypatch.setattr(fit, "run", lambda *args: seen.append(args))
    out = ["fit", "--out", str(tmp_path / "fit.json")]
    cli.main([*out, "--start", "shipped", "--set", "agent2d.self_pass_distance=12.5"])
    cli.main([*out, "--identification-weight", "0", "--sigma", "0.02", "--learning-rate", "0.01"])
    assert seen[0][-5:] == (
        "shipped",
        fit.IDENTIFICATION_WEIGHT,
        fit.SIGMA,
        fit.LEARNING_RATE,
        {"agent2d.self_pass_distance": 12.5},
    )
    assert seen[1][-5:] == ("designed", 0.0, 0.02, 0.01, {})
    settled = fit.start_values("shipped", {"agent2d.self_pass_distance": 12.5})
    index = fit.field_names().index("agent2d.self_pass_distance")
    assert settled[index] == pytest.approx(0.5)  # the middle of its box [0, 25]
    np.testing.assert_array_equal(np.delete(settled, index), np.delete(fit.shipped()[0], index))
    np.testing.assert_array_equal(fit.start_values("shipped"), fit.shipped()[0])
    np.testing.assert_array_equal(fit.start_values("designed"), fit.designed_values())
    assert not np.array_equal(fit.start_values("shipped"), fit.designed_values())
    with pytest.raises(ValueError, match="unknown start 'fit14'; valid: designed, shipped"):
        fit.start_values("fit14")


def test_the_search_may_start_from_a_fit_file(tmp_path):
    """`otlpp fit --start PATH`: a fit file's candidate, accepted or not, is where the next
    search begins (its values and, unmeasured, its formations); a file with no candidate is
    refused by name."""
    candidate = fit.physical(fit.designed_values())
    candidate["agent2d"]["self_pass_distance"] = 15.0
    candidate["helios"]["support_depth"] = 1.5
    path = tmp_path / "rejected.json"
    path.write_text(json.dumps({"accepted": False, "candidate": candidate}))
    values = fit.start_values(str(path))
    index = fit.field_names().index("agent2d.self_pass_distance")
    assert values[index] == pytest.approx(0.6)  # 15 in its box [0, 25]
    np.testing.assert_allclose(values, fit.unit_values(candidate))
    formations, history = fit.start_formations(str(path), None, values, 64, 0, None)
    assert formations["helios"]["support_depth"] == 1.5 and history == []
    assert "self_pass_distance" not in formations["agent2d"]
    not_a_fit = tmp_path / "reference.json"
    not_a_fit.write_text(json.dumps({"meta": {}, "cells": {}}))
    with pytest.raises(ValueError, match="reference.json is not a fit file"):
        fit.start_values(str(not_a_fit))


def test_the_fit_files_folder_is_made_before_the_search_and_a_folder_is_refused(
    tmp_path, monkeypatch
):
    """The fit file is written after the whole search: `otlpp fit --out` makes its folder
    first (a search of an hour once ended in FileNotFoundError), and an --out that is a
    folder is refused by name before any play."""
    from otlpp_jax import cli

    seen = []
    monkeypatch.setattr(fit, "run", lambda *args: seen.append(args))
    out = tmp_path / "new" / "fits" / "fit.json"
    cli.main(["fit", "--out", str(out)])
    assert out.parent.is_dir() and seen[0][1] == str(out)
    with pytest.raises(SystemExit, match=f"--out {tmp_path} is a directory"):
        cli.main(["fit", "--out", str(tmp_path)])
    assert len(seen) == 1
