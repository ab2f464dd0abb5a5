"""Whether PLASTIC-Policy's team models of the surrogate's styles tell the real teammates apart.

The real (s, s') pairs come from `otlpp calibrate --transitions` (`data/hfo_transitions.npz`):
fixed calibration policies played with each real teammate. Each of the five styles' team
models is fitted on the surrogate's pairs of the same policy with that style, and the
beliefs (Fig. 1 line 17) are updated over runs of GAMES consecutive real episodes, as OTLPP
identifies before it transfers. The check asks whether the real teammate moves like its
counterpart style where the policy takes play, with no learned policy in between (`otlpp
policy-fidelity` asks it of a learned library in real HFO, where the DQN's states differ).
"""

import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import beliefs, task, team_model
from surrogate import calibration, fidelity, styles
from surrogate.env import EnvParams, HalfField2v2, observe

TRANSITIONS_PATH = Path(__file__).parent / "data" / "hfo_transitions.npz"
GAMES = 25  # OTLPP's identification games (paper, Section 5: PLASTIC-Policy for 25 games)
ENVS_PER_STYLE = 16  # the surrogate envs that record each style's team model...
MODEL_STEPS = 400  # ...each this many steps: about 6,300 in-trial pairs (70 episodes) a style
ENV = HalfField2v2()
# Team-model draws an identification pools: one draw's share of a teammate's 8 runs moved by
# up to 0.5 between keys (shipped fit, 2026-12-18), more than the runs' own noise.
DRAWS = 4


def still(states, next_states):
    """The pairs in which no feature changed. Real HFO's DRIBBLE may hold the ball while
    every player stands, until the trial's time runs out (a few episodes of the DRIBBLE
    policies, but hundreds of pairs each); the surrogate never freezes, and a frozen step says
    nothing of how the teammate moves."""
    return np.all(states == next_states, axis=-1)


def load(path=TRANSITIONS_PATH):
    """(meta, {(teammate, policy): (states, next_states, episodes)}) of a transitions file,
    its `still` pairs left out (counted in meta's `still_pairs_left_out`)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no real transitions; make them with `otlpp calibrate --transitions "
            f"--write-transitions {path}`"
        )
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        names = sorted({k.rsplit("/", 1)[0] for k in data.files if k != "meta"})
        dtypes = {"states": np.float32, "next_states": np.float32, "episodes": np.int32}
        cells = {
            tuple(name.split("/")): tuple(
                np.asarray(data[f"{name}/{field}"], dtype) for field, dtype in dtypes.items()
            )
            for name in names
        }
    moving = {cell: ~still(*arrays[:2]) for cell, arrays in cells.items()}
    meta["still_pairs_left_out"] = {"/".join(c): int(np.sum(~m)) for c, m in moving.items()}
    return meta, {cell: tuple(a[moving[cell]] for a in arrays) for cell, arrays in cells.items()}


@functools.partial(jax.jit, static_argnames=("steps",))
def _rollout(key, params, policy_index, steps):
    """`steps` steps of the fixed policy `list(calibration.POLICIES)[policy_index]` (traced:
    one compile serves every policy) in every env of `params` (leading env axis): each step's
    12-feature (s, s') and whether s' is in the trial."""
    act = functools.partial(calibration.policy_by_index, policy_index)
    num_envs = params.max_cycles.shape[0]
    reset_key, key = jax.random.split(key)
    _, states = jax.vmap(ENV.reset)(jax.random.split(reset_key, num_envs), params)

    def step(states, key):
        features = jax.vmap(lambda s: observe(s)[1])(states)
        act_keys, step_keys = jnp.split(jax.random.split(key, 2 * num_envs), 2)
        actions = jax.vmap(act)(act_keys, features)
        _, states, _, _, _, info = jax.vmap(ENV.step)(step_keys, states, actions, params)
        in_trial = info["status"] == task.Status.IN_GAME
        pairs = (task.select_features(features), task.select_features(info["hfo_features"]))
        return states, (*pairs, in_trial)

    return jax.lax.scan(step, states, jax.random.split(key, steps))[1]


def surrogate_pairs(
    key, policy, names, envs_per_style=ENVS_PER_STYLE, steps=MODEL_STEPS, worlds=None
):
    """The surrogate's in-trial (s, s') of `policy` with each style of `names`, as real HFO
    records them (the pair that ends a trial is never seen): {name: (states, next_states)},
    all styles in one vmapped rollout. `worlds` ({name: EnvParams}) plays each style with its
    own params (a fit's candidate: its styles, defence and actions); by default each named
    style in `EnvParams(style=...)`."""
    style_of = np.repeat(np.arange(len(names)), envs_per_style)
    worlds = worlds or {n: EnvParams(style=styles.STYLES[n]) for n in names}
    params = jax.tree.map(
        lambda *leaves: jnp.stack([jnp.asarray(x) for x in leaves])[style_of],
        *(worlds[n] for n in names),
    )
    s, s_next, in_trial = (
        np.asarray(a)
        for a in _rollout(key, params, list(calibration.POLICIES).index(policy), steps)
    )
    pairs = {}
    for i, name in enumerate(names):
        keep = in_trial[:, style_of == i]
        pairs[name] = (s[:, style_of == i][keep], s_next[:, style_of == i][keep])
    return pairs


def team_models(
    key, policy, names=None, envs_per_style=ENVS_PER_STYLE, steps=MODEL_STEPS, worlds=None
):
    """(names, stacked team models) of the styles `names` (all five by default), each fitted
    on the surrogate's pairs of `policy` with it (`surrogate_pairs`' `worlds`)."""
    names = list(names or styles.STYLES)
    pairs = surrogate_pairs(key, policy, names, envs_per_style, steps, worlds)
    return names, team_model.stack(equal_models(pairs, names, key))


def equal_models(pairs, names, key):
    """Team models of the `names` of `pairs` ({name: (states, next_states)}), each fitted on a
    random subset (on `key`) of the smallest one's size. A nearest-neighbour model's
    likelihoods grow with its pairs (twice the real pairs: 8-15 mnats a pair more, where
    the styles differ by 1-10), so a style that ends fewer episodes would win for its count."""
    size = min(len(pairs[n][0]) for n in names)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist())
    subsets = [np.sort(rng.choice(len(pairs[n][0]), size, replace=False)) for n in names]
    return [
        team_model.fit(*(a[rows] for a in pairs[n])) for n, rows in zip(names, subsets, strict=True)
    ]


@jax.jit
def _final_beliefs(models, states, next_states, valid):
    """UpdateBeliefs (Fig. 1 line 17) over one run's pairs from uniform beliefs, padded pairs
    (`valid` False) skipped."""

    def step(current, pair):
        state, next_state, ok = pair
        updated = beliefs.update_beliefs(current, models, state, next_state)
        return jnp.where(ok, updated, current), None

    start = beliefs.uniform(models.valid.shape[0])
    return jax.lax.scan(step, start, (states, next_states, valid))[0]


def runs(episodes, games=GAMES):
    """Each pair's run: runs of `games` consecutive episodes by episode number (one with no
    in-trial pair counts too), a last, shorter run marked -1."""
    complete = (episodes.max() + 1) // games
    run = episodes // games
    return np.where(run < complete, run, -1)


def run_rows(episodes, games=GAMES):
    """The pair indices of each complete run (`runs`); ValueError if there is none."""
    run = runs(episodes, games)
    if run.max() < 0:
        raise ValueError(f"{episodes.max() + 1} episodes hold no run of {games} games")
    return [np.flatnonzero(run == r) for r in range(run.max() + 1)]


def identify(models, states, next_states, episodes, games=GAMES):
    """The beliefs at the end of each run of `games` real episodes, from uniform beliefs:
    (runs, models), the runs vmapped over pairs padded to the longest."""
    by_run = run_rows(episodes, games)
    count, length = len(by_run), max(len(rows) for rows in by_run)
    padded = np.zeros((count, length, states.shape[1]), np.float32)
    padded_next = np.zeros_like(padded)
    valid = np.zeros((count, length), bool)
    for r, rows in enumerate(by_run):
        padded[r, : len(rows)], padded_next[r, : len(rows)] = states[rows], next_states[rows]
        valid[r, : len(rows)] = True
    final = jax.vmap(_final_beliefs, in_axes=(None, 0, 0, 0))(models, padded, padded_next, valid)
    return np.asarray(final)


@jax.jit
def _log_factors(models, states, next_states):
    """(pairs, models): each real pair's `beliefs.log_factors` under every stacked model, in
    batches of pairs (the search holds batch x models x rows distances at once)."""
    return jax.lax.map(
        lambda pair: beliefs.log_factors(models, *pair), (states, next_states), batch_size=64
    )


@jax.jit
def _nearest_rows(models, states):
    """(pairs, models): the row of each pair's nearest recorded state in every stacked model,
    in batches of pairs as `_log_factors`."""
    return jax.lax.map(
        lambda state: jax.vmap(team_model.nearest, in_axes=(0, None))(models, state),
        states,
        batch_size=64,
    )


def prediction_errors(models, states, next_states):
    """Where each stacked team model's prediction of the teammate's next position goes wrong,
    in metres, (pairs, models, 2): the teammate's position in the nearest recorded state
    against the pair's (the model recorded other states), and the recorded step's
    displacement against the pair's (the teammate moves otherwise). Their vector sum is the
    error `beliefs.log_factors` scores."""
    rows = np.asarray(_nearest_rows(models, states))
    by_model = np.arange(rows.shape[1])[None]
    recorded, recorded_next = (
        np.asarray(task.teammate_position(np.asarray(x)[by_model, rows]))
        for x in (models.states, models.next_states)
    )
    position = np.asarray(task.teammate_position(states))[:, None]
    step = np.asarray(task.teammate_position(next_states))[:, None] - position
    where = np.linalg.norm(recorded - position, axis=-1)
    moves = np.linalg.norm((recorded_next - recorded) - step, axis=-1)
    return np.stack([where, moves], axis=-1)


def run_margins(factors, counterpart, episodes, games=GAMES):
    """Per run of `games` episodes, from its pairs' log factors (pairs, ..., styles): the
    counterpart style's summed factor minus the best rival's, per pair (nats). It is the run's
    final log-belief ratio before the floor (`beliefs.MIN_BELIEF`) over its length: positive
    where the run picks the counterpart, and smooth where the pick is not. (runs, ...)."""
    by_run = run_rows(episodes, games)
    totals = np.stack([factors[rows].sum(axis=0) for rows in by_run])
    rivals = np.delete(totals, counterpart, axis=-1).max(axis=-1)
    sizes = np.array([max(1, len(rows)) for rows in by_run]).reshape(-1, *[1] * (rivals.ndim - 1))
    return (totals[..., counterpart] - rivals) / sizes


def margins(cells, key, candidates, envs_per_style=ENVS_PER_STYLE, steps=MODEL_STEPS, games=GAMES):
    """{(teammate, policy): `run_margins`, (candidates, runs)} of each candidate's five styles
    ({style: EnvParams} a candidate, as `surrogate_pairs`' `worlds`) on the real cells: all
    candidates' team models (`equal_models` within each candidate) from one rollout a policy,
    on the same `key`, scored in one search."""
    names = list(styles.STYLES)
    keyed = [(c, n) for c in range(len(candidates)) for n in names]
    worlds = {(c, n): world[n] for c, world in enumerate(candidates) for n in names}
    stacked, result = {}, {}
    for (teammate, policy), (states, next_states, episodes) in cells.items():
        if policy not in stacked:
            pairs = surrogate_pairs(key, policy, keyed, envs_per_style, steps, worlds)
            per_candidate = [
                equal_models(pairs, [(c, n) for n in names], key) for c in range(len(candidates))
            ]
            stacked[policy] = team_model.stack(
                [m for models in per_candidate for m in models], rows=envs_per_style * steps
            )
        factors = np.asarray(_log_factors(stacked[policy], states, next_states), np.float64)
        factors = factors.reshape(len(states), len(candidates), len(names))
        counterpart = names.index(fidelity.COUNTERPARTS[teammate])
        result[(teammate, policy)] = run_margins(factors, counterpart, episodes, games).T
    return result


def draw_keys(key, draws=DRAWS):
    """The keys of `draws` team-model draws: `key` itself, then `key` folded with 1, 2, ..."""
    return [key] + [jax.random.fold_in(key, d) for d in range(1, draws)]


def style_models(
    key, policies, draws=DRAWS, envs_per_style=ENVS_PER_STYLE, steps=MODEL_STEPS, worlds=None
):
    """{policy: [(names, stacked team models) of each draw]}: the five styles' `team_models`
    of each policy on `draw_keys(key, draws)`, fitted once for `measure` and `ceiling`."""
    return {
        policy: [
            team_models(k, policy, None, envs_per_style, steps, worlds)
            for k in draw_keys(key, draws)
        ]
        for policy in dict.fromkeys(policies)
    }


def measure(
    cells,
    key,
    games=GAMES,
    envs_per_style=ENVS_PER_STYLE,
    steps=MODEL_STEPS,
    worlds=None,
    draws=DRAWS,
    models=None,
):
    """For each real cell ({(teammate, policy): pairs}, `load`): the styles' names, each run's
    final beliefs and identified style under each of `draws` draws of the team models (per
    policy, on `draw_keys(key, draws)`, `surrogate_pairs`' `worlds`; or `models`, as
    `style_models` gives them), draw-major, and the share of those picks that are the
    counterpart (`fidelity.COUNTERPARTS`)."""
    if models is None:
        policies = [p for _, p in cells]
        models = style_models(key, policies, draws, envs_per_style, steps, worlds)
    result = {}
    for (teammate, policy), (states, next_states, episodes) in cells.items():
        names = models[policy][0][0]
        final = np.concatenate(
            [
                identify(stacked, states, next_states, episodes, games)
                for _, stacked in models[policy]
            ]
        )
        picked = [names[i] for i in np.argmax(final, axis=1)]
        counterpart = fidelity.COUNTERPARTS[teammate]
        result[(teammate, policy)] = {
            "styles": names,
            "draws": len(models[policy]),
            "beliefs": np.round(final, 4).tolist(),
            "identified": picked,
            "counterpart_share": float(np.mean([p == counterpart for p in picked])),
        }
    return result


def ceiling(
    cells,
    key,
    size=ENVS_PER_STYLE * MODEL_STEPS,
    games=GAMES,
    envs_per_style=ENVS_PER_STYLE,
    steps=MODEL_STEPS,
    models=None,
):
    """What team models of the real teammates themselves would do (the check's ceiling, and
    how far the styles are from it): per policy, each real teammate's model is fitted on
    `size` of its pairs from every other run of `games` episodes and identifies the runs it
    never saw (then the halves swap). {(teammate, policy): {"identified": picks among the
    real teammates, "factors": {model: mean log factor a held-out pair, nats}, "errors":
    {model: its mean `prediction_errors` there, metres}}}, the models being the real teammates'
    own and the five styles' (the first draw of `models`, as `style_models` gives them; by
    default `team_models` on `key`, of `envs_per_style` x `steps`)."""
    policies = list(dict.fromkeys(p for _, p in cells))
    if models is None:
        models = style_models(key, policies, 1, envs_per_style, steps)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist())
    result = {}
    for policy in policies:
        mates = [t for t, p in cells if p == policy]
        names, styled_models = models[policy][0]
        picks = {mate: [] for mate in mates}
        factors = {mate: [] for mate in mates}  # (pairs, real models + styles) a half
        errors = {mate: [] for mate in mates}  # (pairs, real models + styles, 2) a half
        run = {mate: runs(cells[(mate, policy)][2], games) for mate in mates}
        for half in (0, 1):
            real = []
            for mate in mates:
                states, next_states, _ = cells[(mate, policy)]
                train = np.flatnonzero((run[mate] >= 0) & (run[mate] % 2 == half))
                rows = np.sort(rng.choice(train, min(size, len(train)), replace=False))
                real.append(team_model.fit(states[rows], next_states[rows]))
            real_models = team_model.stack(real)
            for mate in mates:
                states, next_states, _ = cells[(mate, policy)]
                test = (run[mate] >= 0) & (run[mate] % 2 != half)
                own = np.asarray(_log_factors(real_models, states[test], next_states[test]))
                styled = np.asarray(_log_factors(styled_models, states[test], next_states[test]))
                for r in np.unique(run[mate][test]):
                    in_run = run[mate][test] == r
                    picks[mate].append(mates[int(np.argmax(own[in_run].sum(axis=0)))])
                factors[mate].append(np.concatenate([own, styled], axis=1).astype(np.float64))
                errors[mate].append(
                    np.concatenate(
                        [
                            prediction_errors(m, states[test], next_states[test])
                            for m in (real_models, styled_models)
                        ],
                        axis=1,
                    )
                )
        labels = ["real " + m for m in mates] + names
        for mate in mates:
            means = np.concatenate(factors[mate]).mean(axis=0)
            mean_errors = np.concatenate(errors[mate]).mean(axis=0)
            result[(mate, policy)] = {
                "identified": picks[mate],
                "factors": dict(zip(labels, means.tolist(), strict=True)),
                "errors": dict(zip(labels, mean_errors.tolist(), strict=True)),
                "model_pairs": int(real[mates.index(mate)].size),
            }
    return result


def ceiling_report(result):
    """Markdown: per real cell, how often the real teammates' own models pick it, and each
    model's mean log factor a held-out pair (millinats: nearer 0 is likelier)."""
    models = list(next(iter(result.values()))["factors"])
    lines = [
        "| real teammate | policy | runs | own real models pick it | " + " | ".join(models) + " |",
        "|---" * (len(models) + 4) + "|",
    ]
    for (teammate, policy), row in result.items():
        picks = row["identified"]
        share = f"{picks.count(teammate)} of {len(picks)}"
        factors = [f"{1000 * row['factors'][m]:.1f}" for m in models]
        lines.append(
            f"| {teammate} | {policy} | {len(picks)} | {share} | " + " | ".join(factors) + " |"
        )
    return "\n".join(lines)


def error_report(result):
    """Markdown: per real cell, each model's `prediction_errors` on the held-out pairs
    (metres): where its nearest recorded teammate stood / how its recorded step differs."""
    models = list(next(iter(result.values()))["errors"])
    lines = [
        "| real teammate | policy | " + " | ".join(models) + " |",
        "|---" * (len(models) + 2) + "|",
    ]
    for (teammate, policy), row in result.items():
        errors = [f"{where:.1f} / {moves:.2f}" for where, moves in row["errors"].values()]
        lines.append(f"| {teammate} | {policy} | " + " | ".join(errors) + " |")
    return "\n".join(lines)


def counterpart_shares(result):
    """{teammate: share of its runs, over every policy, that pick its counterpart style}."""
    picks = {}
    for (teammate, _), row in result.items():
        picks.setdefault(teammate, []).extend(row["identified"])
    return {
        t: float(np.mean([p == fidelity.COUNTERPARTS[t] for p in ps])) for t, ps in picks.items()
    }


def report(result):
    """Markdown: per real cell, how often each style was identified over its runs."""
    first = next(iter(result.values()))
    names = first["styles"]
    lines = [
        f"| real teammate | policy | runs of {GAMES} games x {first['draws']} model draws | "
        + " | ".join(names)
        + " |",
        "|---" * (len(names) + 3) + "|",
    ]
    for (teammate, policy), row in result.items():
        counts = [row["identified"].count(n) for n in names]
        cells = [
            f"**{c}**" if n == fidelity.COUNTERPARTS[teammate] else str(c)
            for n, c in zip(names, counts, strict=True)
        ]
        lines.append(
            f"| {teammate} | {policy} | {len(row['identified'])} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def section(meta, result, ceilings=None):
    """The docs page's lines on identification from the transitions file's `meta`,
    `measure`'s result and `ceiling`'s."""
    return [
        "## Identification of the real teammates (offline)",
        "",
        f"`{meta['command']}` (HFO {meta['hfo_commit'][:10]}, {meta['date']}): real HFO's "
        "in-trial (s, s') of fixed policies. PLASTIC-Policy's beliefs over team models of "
        "the five surrogate styles, each fitted on the surrogate's pairs of the same policy "
        f"({ENVS_PER_STYLE} envs x {MODEL_STEPS} steps a style, equal sizes, "
        f"{next(iter(result.values()))['draws']} draws), "
        f"updated over runs of {GAMES} consecutive real episodes from uniform beliefs; the "
        "counterpart style in bold "
        f"(target: picked in at least {fidelity.IDENTIFICATION_TARGET:.0%} of runs). Left "
        "out: pairs in which no feature changed (`identification.still`: HFO's DRIBBLE holding "
        "the ball, every player standing until the trial's time runs out), "
        + ", ".join(f"{n:,} of {cell}" for cell, n in meta["still_pairs_left_out"].items())
        + ".",
        "",
        report(result),
        "",
    ] + (
        [
            "The ceiling: team models of the real teammates themselves, fitted on "
            f"{next(iter(ceilings.values()))['model_pairs']:,} pairs from every other run and "
            "scored on the runs they never saw (then the halves swap), beside the five styles' "
            "models on the same pairs (`identification.ceiling`). A style whose mean log "
            "factor a pair (millinats) is far below the teammate's own model's visits other "
            "states than the real teammate does: the nearest-neighbour model is decided by "
            "where the recorded states lie, in all 12 features.",
            "",
            ceiling_report(ceilings),
            "",
            "Where the error comes from, in metres (`identification.prediction_errors`): the "
            "teammate's position in the nearest recorded state against the real one / the "
            "recorded step against the real step. Where the first dominates, a model is told "
            "apart by where its recorded states lie (in all 12 features) more than by how its "
            "teammate moves from a matched state.",
            "",
            error_report(ceilings),
            "",
        ]
        if ceilings
        else []
    )
