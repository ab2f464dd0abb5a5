"""The fit (`surrogate.fit`): candidates map to the parameters they name, the loss is zero at
the reference and smaller at the truth a synthetic reference was made from, and the committed
fit file is what the surrogate plays."""

import jax
import numpy as np
import pytest

from surrogate import actions, defense, fidelity, fit, fitted, styles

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
            getattr(groups[group], field), low + candidates[:, i] * (high - low), rtol=1e-6
        )
    free = [f for f in styles.FIELDS if ("helios", f) not in fit.FITTED]
    for field in free:
        np.testing.assert_allclose(
            params.style.__getattribute__(field),
            getattr(styles.DESIGNED_STYLES["helios"], field),
            rtol=1e-6,
        )


def _reference_from(row):
    cell = {k: row[k] for k in (*fidelity.OUTCOMES, "cycles", "team_view")}
    return {"meta": {}, "cells": {TEAMMATE: {POLICY: {**cell, "held_out": False}}}}


def test_loss_is_zero_at_the_reference_and_lower_at_the_truth():
    truth = fit.designed_values().copy()
    truth[fit.FITTED.index(("defense", "press_cycles"))] = 0.9
    truth[fit.FITTED.index(("actions", "dribble_shot_range"))] = 0.1
    key = jax.random.key(3)
    probe = {"meta": {}, "cells": {TEAMMATE: {POLICY: {"held_out": False}}}}
    made = fit.measure(truth[None], probe, 400, key)[(TEAMMATE, POLICY)][0]
    reference = _reference_from(made)
    assert fit.cell_loss(reference["cells"][TEAMMATE][POLICY], made) == pytest.approx(0, abs=1e-9)
    candidates = np.stack([fit.designed_values(), truth])
    losses = fit.losses(fit.measure(candidates, reference, 400, jax.random.key(4)), reference)
    assert losses[1] < losses[0], losses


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
