"""Fit the surrogate to real HFO (`otlpp fit`): the agent2d and helios formations and the
defence's by least squares, then a gradient search over the styles' other fields, the
defence's and the agent's kick actions against the reference file (`surrogate.fidelity`).

A formation (where a teammate waits, `teammate.support_position`; where the defender blocks
and the goalie guards, `defense`) is fitted so that the surrogate's players stand where the
real ones do: the least-squares fit of each one's position on the ball's (`team_view` and
`defense_view`, pooled over the fitted cells) is measured in both simulators, and the
formation's coefficients are moved by the difference until the two agree (a fixed-point
iteration: players lag their targets and chase loose balls, so a target is not a mean
position). The search cannot then trade where a player stands for the outcomes (fit16 moved
the defender's block 5 m the wrong way, 2026-12-18).

A candidate is one value per `FITTED` parameter, in [0, 1] of its range. Every generation
plays each fitted cell (real teammate x fixed policy, `held_out` cells excluded) with every
candidate on the same episodes (common random numbers: one program per policy, the candidates
on a vmapped axis), scores them by `losses`, and steps the values down the loss's gradient as
antithetic evolution strategies estimate it. The result is `data/fitted.json`, which
`surrogate.styles`, `surrogate.defense` and `surrogate.actions` read: the fitted values, the
losses before and after, and which parameters stayed free.
"""

import datetime
import json
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm import tqdm

from surrogate import (
    actions,
    calibration,
    defense,
    defense_view,
    fidelity,
    fitted,
    identification,
    styles,
    team_view,
)
from surrogate.env import EnvParams

FIT_PATH = fitted.FIT_PATH
# What the search moves: the styles of the two teammates HFO has offline, the defence they
# both play against, and how the agent's kick actions behave. The rest stays as designed;
# physics is rcssserver's.
FITTED_STYLE_FIELDS = (
    "shoot_range",
    "shot_safety",
    "pass_tendency",
    "pass_opening",
    "pass_lead",
    "dribble_distance",
    "dribble_safety",
    "marking_response",
    "intercept_margin",
    "idle_margin",
    "run_power",
    "self_pass_distance",
    "self_pass_end_x",
)
# Formations the fixed point fits (`fit_formations`) rather than the search: {(player, axis,
# input): field}, each a coefficient of the least squares of where a player stands on the
# ball's position (FORMATION_INPUTS) and the field that sets it. The teammate's
# (`team_view.formation`; a fitted formation has no side term, support_width 0) and the
# defence's (`defense_view.formation`): the defender's block (`defense.block_position`) and
# the goalie's line.
FORMATION_INPUTS = team_view.BALL_FORMATION_INPUTS
AXES = ("x", "y")
FORMATION_FIELDS = {
    ("teammate", "x", "constant"): "support_depth",
    ("teammate", "x", "ball_x"): "support_follow",
    ("teammate", "y", "constant"): "support_offset",
    ("teammate", "y", "ball_x"): "support_drift",
    ("teammate", "y", "ball_y"): "support_spread",
}
DEFENSE_FORMATION_FIELDS = {
    ("defender", "x", "constant"): "block_depth",
    ("defender", "x", "ball_x"): "block_follow",
    ("defender", "y", "constant"): "block_offset",
    ("defender", "y", "ball_y"): "block_spread",
    ("goalie", "x", "constant"): "goalie_line_x",
}
FORMATION_GROUPS = {
    **{style: FORMATION_FIELDS for style in fidelity.COUNTERPARTS.values()},
    "defense": DEFENSE_FORMATION_FIELDS,
}
FITTED_DEFENSE_FIELDS = ("press_cycles", "chase_slack", "goalie_slack")
FITTED_ACTION_FIELDS = tuple(actions.ACTION_BOUNDS)
FITTED = tuple(
    [(name, field) for name in fidelity.COUNTERPARTS.values() for field in FITTED_STYLE_FIELDS]
    + [("defense", field) for field in FITTED_DEFENSE_FIELDS]
    + [("actions", field) for field in FITTED_ACTION_FIELDS]
)
GROUPS = {  # the designed values and the search box of every group of parameters
    "defense": (defense.DefenseParams(), defense.DEFENSE_BOUNDS),
    "actions": (actions.ActionParams(), actions.ACTION_BOUNDS),
    **{name: (style, styles.STYLE_BOUNDS) for name, style in styles.DESIGNED_STYLES.items()},
}
OUTCOMES = fidelity.OUTCOMES
VIEW_WEIGHT = 0.5  # the team view counts half as much as outcomes and lengths
# Where episodes end (`end_zone_residuals`), each outcome's share in each end zone, half
# weighted: real noop captures lie at x < 30 in .13-.19 of episodes, the surrogate's in
# .02-.08, and at x > 47 in .03-.10 against .14-.16 (2026-12-25), with every outcome
# fraction within 0.05.
ZONE_WEIGHT = 0.5
SHARE_TOLERANCE = 0.05  # a context's share of transitions
SPEED_TOLERANCE = 0.15  # relative error of the teammate's mean speed in a context...
SPEED_FLOOR = 0.2  # ...plus this many metres a step
VIEW_CAP = 3.0  # no team-view residual counts more than this many tolerances
POSITION_TOLERANCE = 2.0  # metres: where a defender stands (`defense_residuals`)
MARGIN_TOLERANCE = 0.005  # nats a pair: a run this far ahead of its rivals counts as sure
# The identification loss against the mean cell loss: the shipped fit's is about 1 beside a
# cell loss of 18, and 9 candidates around it spread 0.6-2.3 (2026-12-18), so at 4 it moves
# the objective by up to 7, as much as the cells' own differences between candidates.
IDENTIFICATION_WEIGHT = 4.0
# The search's step: candidates +-SIGMA along random directions (unit values), Adam at
# LEARNING_RATE. At 12 candidates and 64 episodes a cell its centre loss moved by as much as
# its steps (fit26, 2026-12-18): `otlpp fit --sigma --learning-rate` take smaller ones.
SIGMA = 0.05
LEARNING_RATE = 0.03


def bounds(group, field):
    """The search range of one FITTED parameter."""
    return GROUPS[group][1][field]


def unit_values(groups):
    """The FITTED parameters of {group: {field: value}} (as designed where absent), in [0, 1]
    of their ranges."""
    values = []
    for group, field in FITTED:
        low, high = bounds(group, field)
        value = groups.get(group, {}).get(field, getattr(GROUPS[group][0], field))
        values.append((value - low) / (high - low))
    return np.clip(np.array(values, np.float64), 0.0, 1.0)


def designed_values():
    """The FITTED parameters as designed (before any fit), in [0, 1] of their ranges."""
    return unit_values({})


def formations_of(groups):
    """{group: {field: value}} of the formation fields (FORMATION_GROUPS, STYLE_SIDE) in
    `groups`, a fit's {group: {field: value}}."""
    return {
        group: {f: groups[group][f] for f in (*fields.values(), *STYLE_SIDE) if f in groups[group]}
        for group, fields in FORMATION_GROUPS.items()
        if group in groups
    }


def shipped():
    """(unit values, formations) of the fit the surrogate plays now (`fitted.values`): what a
    new fit must beat before it replaces it."""
    groups = fitted.values()
    return unit_values(groups), formations_of(groups)


# Where a fit's search may begin (`start_groups`): these, or the path of a fit file.
START_SOURCES = ("designed", "shipped")


def start_groups(source):
    """{group: {field: value}} a fit begins from: the designed values ({}), the shipped fit's,
    or the candidate of a fit file `otlpp fit --out` wrote, accepted or not (a rejected search
    goes on from where it ended). ValueError naming a start that is none of these."""
    if source == "designed":
        return {}
    if source == "shipped":
        return fitted.values()
    path = Path(source)
    if not path.is_file():
        raise ValueError(
            f"unknown start {source!r}; valid: {', '.join(START_SOURCES)} or the path of a "
            "fit file (`otlpp fit --out`)"
        )
    try:
        candidate = json.loads(path.read_text())["candidate"]
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise ValueError(f"{path} is not a fit file of `otlpp fit --out` (no candidate)") from error
    unknown = sorted(set(candidate) - set(GROUPS))
    if unknown:
        raise ValueError(f"{path}: unknown groups {unknown}; valid: {', '.join(GROUPS)}")
    return candidate


def start_values(source, settings=None):
    """The unit values a fit begins from (`start_groups`: the designed values, the shipped
    fit's, or a fit file's candidate; a search from the designed values of 10 generations of
    8 ended far worse on the held-out cells than fit14, 2026-12-18), with `settings`
    ({"group.field": value}, `otlpp fit --set`) in place: a start the scan and the search move
    from, not a value the fit keeps unless its check accepts it. ValueError naming an unknown
    start or field, or a value off its box."""
    values = unit_values(start_groups(source))
    for name, value in (settings or {}).items():
        if name not in field_names():
            raise ValueError(f"unknown field {name}; valid: {', '.join(field_names())}")
        low, high = bounds(*name.split("."))
        if not low <= value <= high:
            raise ValueError(f"{name}={value} is outside its box [{low}, {high}]")
        values[field_names().index(name)] = (value - low) / (high - low)
    return values


def physical(unit_values):
    """{group: {field: value}} of one candidate given in [0, 1] of each range."""
    result = {}
    for (group, field), u in zip(FITTED, np.asarray(unit_values, np.float64), strict=True):
        low, high = bounds(group, field)
        result.setdefault(group, {})[field] = float(low + np.clip(u, 0.0, 1.0) * (high - low))
    return result


def start_formations(start, reference, unit_values, episodes, iterations, key):
    """(formations, history) a fit plays: `fit_formations`' fixed point of `iterations`
    rounds at `unit_values`, or with none the formations of `start` unmeasured (the shipped
    fit's, a fit file's, or the designed ones: {}), so a scan can move other fields alone."""
    if iterations == 0:
        return formations_of(start_groups(start)), []
    return fit_formations(reference, unit_values, episodes, iterations, key)


def env_params(candidates, teammate, formations=None):
    """EnvParams of every candidate (leading axis) with `teammate`'s counterpart style;
    `formations` ({style: {field: value}}, `fit_formations`) replace the designed formation."""
    name = fidelity.COUNTERPARTS[teammate]
    candidates = jnp.asarray(candidates, jnp.float32)
    count = candidates.shape[0]
    formations = formations or {}

    def column(group, field, default):
        if (group, field) in FITTED:
            low, high = bounds(group, field)
            return low + jnp.clip(candidates[:, FITTED.index((group, field))], 0, 1) * (high - low)
        return jnp.full(count, formations.get(group, {}).get(field, default), jnp.float32)

    def group(kind, group_name):
        designed = GROUPS[group_name][0]
        return kind(
            **{f: column(group_name, f, getattr(designed, f)) for f in GROUPS[group_name][1]}
        )

    return EnvParams(
        style=group(styles.TeammateStyle, name),
        defense=group(defense.DefenseParams, "defense"),
        agent=group(actions.ActionParams, "actions"),
        max_untouched=jnp.full(count, EnvParams.max_untouched, jnp.int32),
        max_cycles=jnp.full(count, EnvParams.max_cycles, jnp.int32),
    )


def measure(candidates, reference, episodes, key, held_out=False, formations=None):
    """Every candidate's row for each cell of `reference` (fitted cells, or the held-out
    ones): {(teammate, policy): [row per candidate]} (`fidelity.measure_params`)."""
    candidates = np.atleast_2d(candidates)
    params = {
        (teammate, policy): env_params(candidates, teammate, formations)
        for teammate, policy, _ in fidelity.cells(reference, held_out=held_out)
    }
    return fidelity.measure_params(params, episodes, key)


def pooled(views):
    """View sums (team or defence) pooled over cells, in float64."""
    return np.sum([np.asarray(v, np.float64) for v in views], axis=0)


def team_coefficients(views):
    """{"teammate": `team_view.formation`'s coefficients on FORMATION_INPUTS} of team-view
    sums pooled over cells."""
    return {"teammate": team_view.formation(pooled(views), FORMATION_INPUTS)[0]}


def defense_coefficients(views):
    """{player: `defense_view.formation`'s coefficients} of defence-view sums pooled over
    cells."""
    return {player: fit[0] for player, fit in defense_view.formation(pooled(views))[0].items()}


def ball_centre(views):
    """The ball's mean position (metres) over transitions with the teammate away from it,
    from team-view sums pooled over cells: where `centred_formation` takes its constants."""
    moments = pooled(views)[-(team_view.FORMATION_VARIABLES**2) :]
    return moments[1:3] / moments[0]


def defense_centre(views):
    """The ball's mean position (metres) over the steps of defence-view sums pooled over
    cells."""
    moments = pooled(views)
    return moments[1:3] / moments[0]


def centred_formation(coefficients, fields, centre):
    """The coefficients `fields` ({(player, axis, input): field}) names, in its order, out of
    {player: coefficients (AXES, FORMATION_INPUTS)}; the constants taken at the ball position
    `centre` rather than at (0, 0), so constants and gains move independently."""
    values = []
    for player, axis, term in fields:
        row = np.asarray(coefficients[player], np.float64)[AXES.index(axis)]
        values.append(
            row[0] + row[1:] @ centre if term == "constant" else row[FORMATION_INPUTS.index(term)]
        )
    return np.array(values)


def formation_values(centred, fields, centre):
    """The field values (in `fields`' order) of a formation whose centred coefficients are
    `centred`: each constant less its axis's fitted gains times the centre."""
    named = dict(zip(fields, np.asarray(centred, np.float64), strict=True))
    values = []
    for (player, axis, term), value in named.items():
        if term == "constant":
            gains = [named.get((player, axis, t), 0.0) for t in FORMATION_INPUTS[1:]]
            value = value - np.dot(gains, centre)
        values.append(value)
    return np.array(values)


STYLE_SIDE = {"support_width": 0.0}  # a fitted style formation has no side term


def group_formation(group, centred, centre):
    """{field: value} of `group`'s fitted formation (FORMATION_GROUPS), inside its bounds;
    a style's with no side term."""
    fields = FORMATION_GROUPS[group]
    names = list(fields.values())
    low, high = np.array([GROUPS[group][1][f] for f in names]).T
    values = np.clip(formation_values(centred, fields, centre), low, high)
    side = STYLE_SIDE if group in styles.DESIGNED_STYLES else {}
    return {**dict(zip(names, values.tolist(), strict=True)), **side}


class FormationReader(NamedTuple):
    """How one formation is read from rows ({cell: row}): the cells it pools (`keep`), the
    view they hold it in, the coefficients of those views and the ball's centre in them."""

    keep: Callable
    view: str
    coefficients: Callable
    centre: Callable


def formation_readers(reference):
    """{group: FormationReader} of each formation the fixed point fits: a teammate's from its
    own cells' team views; the defence's from every cell's defence view, where the reference
    has one in each fitted cell."""
    cells = list(fidelity.cells(reference, held_out=False))
    readers = {
        fidelity.COUNTERPARTS[teammate]: FormationReader(
            lambda cell, teammate=teammate: cell[0] == teammate,
            "team_view",
            team_coefficients,
            ball_centre,
        )
        for teammate in dict.fromkeys(t for t, _, _ in cells)
    }
    if all("defense_view" in cell for *_, cell in cells):
        readers["defense"] = FormationReader(
            lambda cell: True, "defense_view", defense_coefficients, defense_centre
        )
    return readers


def fit_formations(reference, unit_values, episodes, iterations, key, progress=True):
    """The formations (FORMATION_GROUPS: the agent2d and helios teammates', the defence's)
    whose measured formations match real HFO's, the other fitted parameters at `unit_values`.
    From the real coefficients taken as targets, each iteration moves the targets by the
    difference between real and measured, with the constants centred on the real ball's mean
    position and every iteration on the same episodes (`key`). Returns ({group: {field:
    value}}, history)."""
    readers = formation_readers(reference)
    real_rows = {(t, p): cell for t, p, cell in fidelity.cells(reference, held_out=False)}

    def read(group, rows, centre=None):
        reader = readers[group]
        views = [row[reader.view] for cell, row in rows.items() if reader.keep(cell)]
        centre = reader.centre(views) if centre is None else centre
        return centred_formation(
            reader.coefficients(views), FORMATION_GROUPS[group], centre
        ), centre

    real, centres = {}, {}
    for group in readers:
        real[group], centres[group] = read(group, real_rows)
    targets = dict(real)
    history = []
    for iteration in tqdm(range(iterations + 1), desc="formation", disable=not progress):
        formations = {g: group_formation(g, targets[g], centres[g]) for g in readers}
        rows = measure(unit_values, reference, episodes, key, formations=formations)
        rows = {cell: per[0] for cell, per in rows.items()}
        for group in readers:
            measured, _ = read(group, rows, centres[group])
            history.append(
                {
                    "iteration": iteration,
                    "group": group,
                    "targets": np.round(targets[group], 3).tolist(),
                    "real": np.round(real[group], 3).tolist(),
                    "measured": np.round(measured, 3).tolist(),
                }
            )
            if iteration < iterations:  # the last round only measures where the fit ended
                targets[group] = targets[group] + real[group] - measured
    return formations, history


def view_residuals(real_view, measured_view):
    """Team-view residuals in tolerance units, each at most VIEW_CAP in size (a context seen
    in few transitions has a noisy speed): each context's share, and its mean speed."""
    real = team_view.summarize(real_view)["contexts"]
    measured = team_view.summarize(measured_view)["contexts"]
    residuals = []
    for context in team_view.CONTEXTS:
        r, m = real[context], measured[context]
        residuals.append((m["share"] - r["share"]) / SHARE_TOLERANCE)
        speed = r["speed"]["mean"]
        tolerance = SPEED_FLOOR + SPEED_TOLERANCE * speed
        residuals.append((m["speed"]["mean"] - speed) / tolerance)
    return VIEW_CAP * np.tanh(np.array(residuals) / VIEW_CAP)


def defense_residuals(real_view, measured_view):
    """Defence-view residuals in POSITION_TOLERANCE units, each at most VIEW_CAP in size:
    where the goalie and the defender stand (`defense_view.formation`) with the ball at each
    of `defense_view.READ_AT`."""
    at = np.column_stack([np.ones(len(defense_view.READ_AT)), defense_view.READ_AT])
    real, measured = (defense_view.formation(v)[0] for v in (real_view, measured_view))
    residuals = [
        (at @ measured[player][0].T - at @ real[player][0].T) / POSITION_TOLERANCE
        for player in defense_view.PLAYERS
    ]
    return VIEW_CAP * np.tanh(np.ravel(residuals) / VIEW_CAP)


def outcome_loss(real, row):
    """A cell's outcomes and episode length: squared residuals in units of their tolerances."""
    outcomes = np.array([(row[o] - real[o]) / fidelity.OUTCOME_TOLERANCE for o in OUTCOMES])
    length = np.log(row["cycles"] / real["cycles"]) / fidelity.LENGTH_TOLERANCE
    return float(np.sum(outcomes**2) + length**2)


def end_zone_residuals(real, row):
    """Each outcome's share of episodes ending in each end zone (`calibration.END_ZONE_EDGES`),
    the surrogate's minus real HFO's, in units of the outcome tolerance: where play is lost,
    which the outcome fractions alone leave free."""
    shares = calibration.end_zone_shares(row["end_zones"], row["episodes"])
    return np.ravel(
        [
            (np.asarray(shares[o]) - np.asarray(real["end_zones"][o])) / fidelity.OUTCOME_TOLERANCE
            for o in OUTCOMES
        ]
    )


def cell_loss(real, row):
    """One cell's loss: `outcome_loss`, the sum of squared `end_zone_residuals`, half weighted,
    the team view's residuals, half weighted, and the defence view's, half weighted, where
    the reference recorded them."""
    view = view_residuals(real["team_view"], row["team_view"])
    loss = outcome_loss(real, row) + VIEW_WEIGHT * float(np.mean(view**2))
    if "end_zones" in real:
        loss += ZONE_WEIGHT * float(np.sum(end_zone_residuals(real, row) ** 2))
    if "defense_view" in real:
        defence = defense_residuals(real["defense_view"], row["defense_view"])
        loss += VIEW_WEIGHT * float(np.mean(defence**2))
    return loss


def losses(rows, reference):
    """Mean cell loss of every candidate over the measured cells."""
    total = 0.0
    for (teammate, policy), per_candidate in rows.items():
        real = reference["cells"][teammate][policy]
        total = total + np.array([cell_loss(real, row) for row in per_candidate])
    return total / len(rows)


def identification_losses(candidates, formations, key, transitions=None):
    """Each candidate's identification loss: over the runs of the committed real pairs, the
    mean of max(0, 1 - margin / MARGIN_TOLERANCE)^2 (`identification.margins`), 1 where the
    counterpart ties its best rival and 0 once it leads by the tolerance: a smooth count of
    the runs that would not pick it, which a search can descend."""
    _, cells = identification.load(transitions or identification.TRANSITIONS_PATH)
    worlds = [identification_worlds(c, formations) for c in candidates]
    margins = identification.margins(cells, key, worlds)
    shortfall = [np.maximum(0.0, 1.0 - m / MARGIN_TOLERANCE) ** 2 for m in margins.values()]
    return np.mean(np.concatenate(shortfall, axis=1), axis=1)


def objective(candidates, reference, episodes, key, formations, identification_weight):
    """What the scan and the search minimise: each candidate's mean cell loss (`losses`)
    plus `identification_weight` times its `identification_losses` (none at weight 0)."""
    total = losses(measure(candidates, reference, episodes, key, formations=formations), reference)
    if identification_weight:
        total = total + identification_weight * identification_losses(
            candidates, formations, jax.random.fold_in(key, 3)
        )
    return total


def field_names():
    """Every FITTED parameter as `group.field`, the names `otlpp fit --scan` takes."""
    return [f"{group}.{field}" for group, field in FITTED]


def expand_fields(names):
    """`group.field` names, and a group's name for all its FITTED fields, as `group.field`
    names (in FITTED's order); ValueError naming the first unknown name."""
    groups = list(dict.fromkeys(group for group, _ in FITTED))
    for name in names:
        if name not in groups and name not in field_names():
            raise ValueError(
                f"unknown field or group {name}; valid: {', '.join(groups)} or "
                f"{', '.join(field_names())}"
            )
    return [f"{g}.{f}" for g, f in FITTED if g in names or f"{g}.{f}" in names]


def scan(values, fields, points, loss_of, progress=True):
    """A coarse coordinate scan before the search: for each `group.field` of `fields` in turn,
    `points` values evenly across its box, the others at the current values, scored in one
    call of `loss_of` (candidates -> losses); the best (the current values included) is kept.
    The search's few random pairs miss a valley far along one field from a design point on
    a bound (helios's shot_safety, 2026-12-17). Returns (values, history)."""
    values = np.asarray(values, np.float64).copy()
    history = []
    for name in tqdm(fields, desc="scan", disable=not progress or not fields):
        index = field_names().index(name)
        candidates = np.repeat(values[None], points + 1, axis=0)
        candidates[1:, index] = np.linspace(0.0, 1.0, points)
        scores = np.asarray(loss_of(candidates), np.float64)
        values = candidates[int(np.argmin(scores))]
        group, field = FITTED[index]
        history.append(
            {"field": name, "losses": scores.tolist(), "value": physical(values)[group][field]}
        )
    return values, history


def search(
    reference,
    generations=16,
    population=24,
    episodes=128,
    seed=0,
    sigma=SIGMA,
    learning_rate=LEARNING_RATE,
    progress=True,
    formations=None,
    start=None,
    held=(),
    identification_weight=IDENTIFICATION_WEIGHT,
):
    """Antithetic evolution strategies on `objective` from `start` (the designed values unless
    given), the `held` fields (`group.field`) kept where they start; returns (values, history).

    Each generation plays the current values and `population / 2` pairs of them moved by
    +-sigma along random directions, all on the same episodes (common random numbers: a
    pair's loss difference is its direction's effect, not the episodes'), estimates the
    loss's gradient from the pairs and takes an Adam step, staying in [0, 1]."""
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    values = jnp.asarray(designed_values() if start is None else start, jnp.float32)
    optimizer = optax.adam(learning_rate)
    opt_state = optimizer.init(values)
    pairs = max(1, population // 2)
    moving = np.array([name not in held for name in field_names()], np.float64)
    history = []
    for generation in tqdm(range(generations), desc="fit", disable=not progress):
        directions = rng.standard_normal((pairs, values.size)) * moving
        centre = np.asarray(values, np.float64)
        candidates = np.concatenate(
            [centre[None], centre + sigma * directions, centre - sigma * directions]
        )
        scores = objective(
            np.clip(candidates, 0, 1),
            reference,
            episodes,
            jax.random.fold_in(key, generation),
            formations,
            identification_weight,
        )
        plus, minus = scores[1 : 1 + pairs], scores[1 + pairs :]
        gradient = ((plus - minus)[:, None] * directions).sum(axis=0) / (2 * sigma * pairs)
        updates, opt_state = optimizer.update(jnp.asarray(gradient, jnp.float32), opt_state)
        values = jnp.clip(optax.apply_updates(values, updates), 0.0, 1.0)
        history.append(
            {"generation": generation, "loss": float(scores[0]), "best_loss": float(scores.min())}
        )
    return np.asarray(values, np.float64), history


CHECK_SOURCES = ("designed", "fitted", "shipped")
BASELINES = ("designed", "shipped")  # what a candidate must beat on the check


def check_sources(values, formations):
    """{source: (unit values, formations)} of CHECK_SOURCES: the designed values, the
    candidate's and the shipped fit's."""
    return dict(
        zip(
            CHECK_SOURCES,
            [(designed_values(), None), (values, formations), shipped()],
            strict=True,
        )
    )


def check(values, formations, reference, episodes, key):
    """The rows of the designed values, of `values` and of the shipped fit (`shipped`) for
    every cell, held-out ones too, on the same `episodes` fresh episodes:
    {cell: {source: row}} over CHECK_SOURCES."""
    rows = {}
    for source, (candidate, formations_) in check_sources(values, formations).items():
        for held_out in (False, True):
            measured = measure(candidate, reference, episodes, key, held_out, formations_)
            for cell, per_candidate in measured.items():
                rows.setdefault(cell, {})[source] = per_candidate[0]
    return rows


def identification_shares(values, formations, key, transitions=None, draws=identification.DRAWS):
    """{teammate: share of runs identifying its counterpart} (`identification.measure` over
    the committed real pairs) when agent2d and helios play the unit `values` and every style
    the candidate's defence and actions: how recognisable the candidate's teammates are as
    the real ones, which outcomes alone do not say."""
    _, cells = identification.load(transitions or identification.TRANSITIONS_PATH)
    worlds = identification_worlds(values, formations)
    return identification.counterpart_shares(
        identification.measure(cells, key, worlds=worlds, draws=draws)
    )


def identification_worlds(values, formations=None):
    """{style: EnvParams} of the five styles when agent2d and helios play the unit `values`
    and every style the candidate's defence and actions."""
    worlds = {
        fidelity.COUNTERPARTS[t]: jax.tree.map(
            lambda x: x[0], env_params(np.asarray(values)[None], t, formations)
        )
        for t in fidelity.COUNTERPARTS
    }
    world = next(iter(worlds.values()))
    for name in styles.STYLES:
        worlds.setdefault(name, world.replace(style=styles.STYLES[name]))
    return worlds


def held_out_loss(rows, reference):
    """Mean `outcome_loss` of the held-out cells among `rows` ({cell: row})."""
    held = [
        outcome_loss(reference["cells"][t][p], row)
        for (t, p), row in rows.items()
        if reference["cells"][t][p].get("held_out")
    ]
    return float(np.mean(held)) if held else 0.0


def fitted_loss(rows, reference):
    """Mean `cell_loss` of the fitted cells (those not held out) among `rows` ({cell: row})."""
    return float(
        np.mean(
            [
                cell_loss(reference["cells"][t][p], row)
                for (t, p), row in rows.items()
                if not reference["cells"][t][p].get("held_out")
            ]
        )
    )


def check_summary(check, reference, source):
    """Of a fit's `check` rows from `source` (one of CHECK_SOURCES): how many cells (held-out
    ones too) meet every target (`fidelity.compare`), and the mean `outcome_loss` of the cells
    held out of the fit."""
    rows = {tuple(name.split("/")): per_source[source] for name, per_source in check.items()}
    met = sum(
        all(ok for *_, ok in fidelity.compare(reference["cells"][t][p], row).values())
        for (t, p), row in rows.items()
    )
    return {"cells_met": met, "held_out_loss": held_out_loss(rows, reference)}


def held_out_change(fit, summary, baseline="designed"):
    """The held-out loss's change, fitted minus `baseline`: the mean over the check's seeds
    and its standard error (0 with one seed: the pooled check's change)."""
    by_seed = fit["meta"]["loss"].get("held_out_by_seed")
    if by_seed is None or len(by_seed[baseline]) < 2:
        change = summary["fitted"]["held_out_loss"] - summary[baseline]["held_out_loss"]
        return {"mean": change, "standard_error": 0.0, "seeds": 1}
    changes = np.subtract(by_seed["fitted"], by_seed[baseline])
    return {
        "mean": float(np.mean(changes)),
        "standard_error": float(np.std(changes, ddof=1) / np.sqrt(len(changes))),
        "seeds": len(changes),
    }


def identifies_as_well(shares, baseline):
    """Whether the fitted candidate identifies every real teammate at least as often as
    `baseline` does (`identification_shares` of both, in the fit file since 2026-12-18;
    true where either was not measured)."""
    if "fitted" not in shares or baseline not in shares:
        return True
    return all(shares["fitted"][t] >= share for t, share in shares[baseline].items())


def decide(fit, reference):
    """Apply the search's candidate (`values`, what the surrogate plays) only if the fresh
    check says that against each of BASELINES in it (the designed values; the shipped fit,
    in checks since 2026-12-18) it lowers the loss over the fitted cells, meets the targets
    in at least as many cells, and raises the loss of the cells held out of the fit (a fit
    that learns its policies by heart) by no more than one standard error over the check's
    seeds (a single check seed moves a candidate's held-out loss by +-5), and identifies
    each real teammate no less often (`identifies_as_well`); otherwise the surrogate stays as
    designed (`values` empty)."""
    loss = fit["meta"]["loss"]
    sources = [s for s in CHECK_SOURCES if s in next(iter(fit["check"].values()))]
    summary = {s: check_summary(fit["check"], reference, s) for s in sources}
    baselines = [b for b in BASELINES if b in sources]
    changes = {b: held_out_change(fit, summary, b) for b in baselines}
    shares = fit["meta"].get("identification", {})
    accepted = all(
        loss["fitted"] < loss[b]
        and summary["fitted"]["cells_met"] >= summary[b]["cells_met"]
        and changes[b]["mean"] <= changes[b]["standard_error"]
        and identifies_as_well(shares, b)
        for b in baselines
    )
    change = changes["designed"]
    shipped_change = (
        {"held_out_change_from_shipped": changes["shipped"]} if "shipped" in changes else {}
    )
    meta = {
        **fit["meta"],
        "check_summary": {**summary, "held_out_change": change, **shipped_change},
    }
    return {
        **fit,
        "meta": meta,
        "accepted": accepted,
        "values": fit["candidate"] if accepted else {},
    }


def written_path(fit, out_path):
    """Where a fit file goes: `out_path`, unless the fit was rejected and `out_path` holds an
    accepted fit, which it would replace with the designed values; then beside it, as
    NAME.rejected.json."""
    out_path = Path(out_path)
    if fit["accepted"] or not out_path.exists():
        return out_path
    if not json.loads(out_path.read_text()).get("accepted", False):
        return out_path
    return out_path.with_suffix(".rejected.json")


def run(
    reference_path,
    out_path,
    generations,
    population,
    episodes,
    check_episodes,
    seed,
    formation_iterations=3,
    scan_fields=(),
    scan_points=5,
    held_fields=(),
    check_seeds=4,
    command="otlpp fit",
    start="designed",
    identification_weight=IDENTIFICATION_WEIGHT,
    sigma=SIGMA,
    learning_rate=LEARNING_RATE,
    start_settings=None,
):
    """`otlpp fit`: from `start` with `start_settings` (`start_values`), the formations, a
    coarse scan of `scan_fields` (`scan`), the search from there (`held_fields` kept where
    they start; its step set by `sigma` and `learning_rate`), the formations again at the
    search's values; check before and after on `check_episodes` fresh episodes per cell
    (held-out cells too) split over `check_seeds` seeds, write the fit file (naming
    `command`, the command line that made it), and print the table."""
    reference = fidelity.load_reference(reference_path)
    key = jax.random.key(seed + 2)
    begin = start_values(start, start_settings)
    formations, formation_history = start_formations(
        start, reference, begin, episodes, formation_iterations, key
    )
    scan_key = jax.random.fold_in(key, 2)
    scanned, scan_history = scan(
        begin,
        scan_fields,
        scan_points,
        lambda candidates: objective(
            candidates, reference, episodes, scan_key, formations, identification_weight
        ),
    )
    best, history = search(
        reference,
        generations,
        population,
        episodes,
        seed,
        formations=formations,
        start=scanned,
        held=held_fields,
        identification_weight=identification_weight,
        sigma=sigma,
        learning_rate=learning_rate,
    )
    if generations or scan_fields:
        formations, more = start_formations(
            start, reference, best, episodes, formation_iterations, jax.random.fold_in(key, 1)
        )
        formation_history += more
    check_key = jax.random.key(seed + 1)
    by_seed = [
        check(best, formations, reference, -(-check_episodes // check_seeds), key_)
        for key_ in (jax.random.fold_in(check_key, s) for s in range(check_seeds))
    ]
    rows = {
        source: {cell: calibration.pool([r[cell][source] for r in by_seed]) for cell in by_seed[0]}
        for source in CHECK_SOURCES
    }
    held_out_by_seed = {
        source: [held_out_loss({c: r[c][source] for c in r}, reference) for r in by_seed]
        for source in CHECK_SOURCES
    }
    loss = {source: fitted_loss(rows_, reference) for source, rows_ in rows.items()}
    shares = {
        source: identification_shares(candidate, formations_, jax.random.fold_in(check_key, 99))
        for source, (candidate, formations_) in check_sources(best, formations).items()
    }
    fit = {
        "meta": {
            "command": command,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
            "reference": {"path": str(reference_path), **reference["meta"]},
            "formation": {
                "method": "least squares of each player's position on the ball's "
                "(team_view.formation, defense_view.formation), matched by fixed-point "
                "iteration",
                "fields": {
                    group: {".".join(key): field for key, field in fields.items()}
                    for group, fields in FORMATION_GROUPS.items()
                },
                "iterations": formation_iterations,
                "history": formation_history,
            },
            "scan": {
                "method": "coordinate scan, evenly across each field's box, before the search",
                "points": scan_points,
                "history": scan_history,
            },
            "search": {
                "method": "antithetic evolution strategies (Adam steps)",
                "start": start,
                "start_settings": dict(start_settings or {}),
                "generations": generations,
                "population": population,
                "episodes_per_cell": episodes,
                "sigma": sigma,
                "learning_rate": learning_rate,
                "seed": seed,
                "identification": {
                    "weight": identification_weight,
                    "margin_tolerance": MARGIN_TOLERANCE,
                },
                "history": history,
            },
            "loss": {
                **loss,
                "check_episodes_per_cell": check_episodes,
                "held_out_by_seed": held_out_by_seed,
            },
            "identification": shares,
            "free": {
                "styles": [
                    f
                    for f in styles.FIELDS
                    if f not in FITTED_STYLE_FIELDS
                    and f not in FORMATION_FIELDS.values()
                    and f != "support_width"
                ],
                "defense": [
                    f
                    for f in defense.DEFENSE_BOUNDS
                    if f not in FITTED_DEFENSE_FIELDS and f not in DEFENSE_FORMATION_FIELDS.values()
                ],
                "actions": [f for f in actions.ACTION_BOUNDS if f not in FITTED_ACTION_FIELDS],
                "held as designed": list(held_fields),
                "physics": "rcssserver's defaults (surrogate.physics)",
                "unfitted styles": [
                    s for s in styles.DESIGNED_STYLES if s not in fidelity.COUNTERPARTS.values()
                ],
            },
        },
        "candidate": {
            group: {**fields, **formations.get(group, {})}
            for group, fields in physical(best).items()
        },
        "check": {
            f"{t}/{p}": {
                source: {
                    k: rows[source][(t, p)][k] for k in (*OUTCOMES, "episodes", "cycles", "steps")
                }
                for source in CHECK_SOURCES
            }
            for (t, p) in rows["fitted"]
        },
    }
    fit = decide(fit, reference)
    out_path = written_path(fit, out_path)
    Path(out_path).write_text(json.dumps(fit, indent=1) + "\n")
    print(fidelity.report(reference, {f"surrogate {s}": rows[s] for s in CHECK_SOURCES}))
    print(
        "loss (mean over fitted cells): " + ", ".join(f"{s} {loss[s]:.2f}" for s in CHECK_SOURCES)
    )
    summaries = fit["meta"]["check_summary"]
    for source in CHECK_SOURCES:
        print(
            f"{source}: {summaries[source]['cells_met']} cells meet every target, "
            f"held-out cells' loss {summaries[source]['held_out_loss']:.2f}"
        )
    for baseline, key_ in (
        ("designed", "held_out_change"),
        ("shipped", "held_out_change_from_shipped"),
    ):
        change = summaries[key_]
        print(
            f"held-out loss change from {baseline} over {change['seeds']} check seeds: "
            f"{change['mean']:+.2f} (standard error {change['standard_error']:.2f}; accepted "
            "only if at most 1 SE)"
        )
    for source, by_teammate in shares.items():
        print(
            f"{source}: real teammates identified in "
            + ", ".join(f"{t} {share:.0%}" for t, share in by_teammate.items())
            + " of runs (accepted only if no lower than the designed values' and the shipped's)"
        )
    if not fit["accepted"]:
        print(f"rejected: no better than the designed values and the shipped fit ({out_path})")
    return fit
