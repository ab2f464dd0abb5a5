"""Fixed agent policies for measuring the surrogate against real HFO (`surrogate.fidelity`).

Each policy maps (key, hfo_features) to an action of `task.Action`, so the same policy plays
in both simulators (`otlpp calibrate` plays them in real HFO). `outcomes` plays one episode per
env, vmapped, and returns outcome fractions, lengths and what the team model sees.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import defense_view, team_view
from surrogate.env import observe

A = task.Action
F = task.FEATURE_INDEX
SHOOT_DISTANCE = 14.0  # metres from the goal centre
FORWARD_DEPTH = 3.0  # agent2d's centre forward waits this far ahead of the ball...
FORWARD_SPACING = 15.0  # ...and at least this far from its teammate,
FORWARD_MAX_X = 45.0  # ...but no nearer the goal line than this (agent2d's formation)

# Where an episode ends: the ball's x (metres) before the last step, in zones split here.
END_ZONE_EDGES = (30.0, 40.0, 47.0)
OUTCOMES = {
    "goal": task.Status.GOAL,
    "captured": task.Status.CAPTURED_BY_DEFENSE,
    "out_of_bounds": task.Status.OUT_OF_BOUNDS,
    "out_of_time": task.Status.OUT_OF_TIME,
}


def _positions(hfo):
    """Self, ball and teammate positions in metres from the 24 features."""

    def xy(i):
        return jnp.stack(
            [task.unnormalize(hfo[i], *task.X_RANGE), task.unnormalize(hfo[i + 1], *task.Y_RANGE)]
        )

    return xy(F["self_x"]), xy(F["ball_x"]), xy(F["teammate_x"])


def goal_distance(hfo):
    """Metres from the agent to the goal centre (feature 6 unnormalised)."""
    return task.unnormalize(hfo[F["goal_centre_proximity"]], 0.0, task.MAX_DISTANCE)


def has_ball(hfo):
    return hfo[F["able_to_kick"]] > 0


def move(hfo):
    """HFO's MOVE for the agent (agent2d's Bhv_BasicMove): intercept when it is nearer the
    ball than its teammate; otherwise take a forward's spot, ahead of the ball and apart from
    the teammate, and wait there."""
    me, ball, mate = _positions(hfo)
    nearer = jnp.linalg.norm(ball - me) < jnp.linalg.norm(ball - mate)
    behind = me[0] < jnp.minimum(ball[0] + FORWARD_DEPTH, FORWARD_MAX_X)
    crowded = jnp.linalg.norm(mate - me) < FORWARD_SPACING
    return jnp.select(
        [nearer, behind, crowded], [A.GO_TO_BALL, A.GO_TO_GOAL, A.GO_AWAY_FROM_TEAMMATE], A.NOOP
    )


def noop_policy(key, hfo):
    """NOOP every step: the teammate plays alone."""
    return jnp.int32(A.NOOP)


def scripted_policy(key, hfo):
    """With the ball: SHOOT within 14 m of goal, else DRIBBLE 4 times in 5 and PASS once;
    without it HFO's MOVE."""
    dribble = jnp.where(jax.random.uniform(key) < 0.8, A.SHORT_DRIBBLE, A.PASS)
    with_ball = jnp.where(goal_distance(hfo) < SHOOT_DISTANCE, A.SHOOT, dribble)
    return jnp.where(has_ball(hfo), with_ball, move(hfo)).astype(jnp.int32)


def random_policy(key, hfo):
    """With the ball: SHOOT .35, DRIBBLE .25, PASS .20, DRIBBLE_TO goal .20 (long dribble);
    without it GO_TO_BALL .50, MOVE .30, MOVE_TO .10 (a random move action), REORIENT and
    NOOP .10 (NOOP)."""
    ball_key, move_key, which_key = jax.random.split(key, 3)
    with_ball = jax.random.choice(
        ball_key,
        jnp.array([A.SHOOT, A.SHORT_DRIBBLE, A.PASS, A.LONG_DRIBBLE]),
        p=jnp.array([0.35, 0.25, 0.20, 0.20]),
    )
    move_to = jax.random.choice(
        which_key,
        jnp.array(
            [
                A.GO_TO_TEAMMATE,
                A.GO_AWAY_FROM_TEAMMATE,
                A.GO_TO_NEAREST_OPPONENT,
                A.GO_AWAY_FROM_OPPONENT,
            ]
        ),
    )
    without = jax.random.choice(move_key, jnp.arange(4), p=jnp.array([0.50, 0.30, 0.10, 0.10]))
    without_ball = jnp.select(
        [without == 0, without == 1, without == 2], [A.GO_TO_BALL, move(hfo), move_to], A.NOOP
    )
    return jnp.where(has_ball(hfo), with_ball, without_ball).astype(jnp.int32)


def passer_policy(key, hfo):
    """With the ball: SHOOT within 14 m of goal, else PASS half the time and LONG_DRIBBLE the
    other half; without it HFO's MOVE (the teammate gets the ball often, the agent runs far)."""
    dribble = jnp.where(jax.random.uniform(key) < 0.5, A.PASS, A.LONG_DRIBBLE)
    with_ball = jnp.where(goal_distance(hfo) < SHOOT_DISTANCE, A.SHOOT, dribble)
    return jnp.where(has_ball(hfo), with_ball, move(hfo)).astype(jnp.int32)


def chaser_policy(key, hfo):
    """Held out of the fit: with the ball SHOOT within 20 m, else SHORT_DRIBBLE; without it
    GO_TO_BALL, whoever is nearer (the agent and teammate contest every loose ball)."""
    with_ball = jnp.where(goal_distance(hfo) < 20.0, A.SHOOT, A.SHORT_DRIBBLE)
    return jnp.where(has_ball(hfo), with_ball, A.GO_TO_BALL).astype(jnp.int32)


def always_policy(action):
    """One kick action at every step (without the ball it goes for the ball, the task's
    fallback): isolates how one HFO kick behaviour keeps, moves and loses the ball."""

    def policy(key, hfo):
        return jnp.int32(action)

    policy.__name__ = f"always_{A(action).name.lower()}"
    return policy


POLICIES = {
    "noop": noop_policy,
    "scripted": scripted_policy,
    "random": random_policy,
    "passer": passer_policy,
    "chaser": chaser_policy,
    "shooter": always_policy(A.SHOOT),
    "dribbler": always_policy(A.SHORT_DRIBBLE),
    "long_dribbler": always_policy(A.LONG_DRIBBLE),
}
# Measured in real HFO but not fitted to: the check that the fit did not learn the fitted
# policies by heart.
HELD_OUT_POLICIES = ("chaser",)


def policy_by_index(index, key, hfo):
    """The fixed policy `list(POLICIES)[index]`, the index traced: `play` compiles once for
    every policy (`play(..., policy_by_index, ..., policy_params=index)`)."""
    branches = [lambda k, h, p=p: jnp.asarray(p(k, h), jnp.int32) for p in POLICIES.values()]
    return jax.lax.switch(index, branches, key, hfo)


def end_zone_shares(end_zones, episodes):
    """Per outcome, each end zone's share of `episodes` episodes, from `end_zones`' counts
    ({outcome: [count per zone]}, `play`'s or `hfo_bridge.calibrate.end_zone_counts`')."""
    return {o: [c / max(episodes, 1) for c in counts] for o, counts in end_zones.items()}


def end_zone(ball_x):
    """Index of END_ZONE_EDGES' zone the ball's x (metres) lies in."""
    return jnp.searchsorted(jnp.asarray(END_ZONE_EDGES), ball_x)


@functools.partial(jax.jit, static_argnames=("env", "policy", "episodes_per_env", "max_steps"))
def play(
    key, env, params, policy, episode_ids, episodes_per_env=1, max_steps=None, policy_params=None
):
    """The first `episodes_per_env` episodes of every env, each env with its own `params`
    (leaves with a leading env axis). Returns per env (leading axis) a dict: `outcomes`, how
    many ended in each of OUTCOMES; `cycles` and `steps`, their total length; `team_view`,
    the sums of their in-trial transitions; `defense_view`, the defence's (`defense_view`);
    `actions`, how often each action was chosen;
    `end_zones`, per outcome how many ended with the ball in each of END_ZONE_EDGES' zones.

    `policy(key, hfo_features)` acts, or `policy(policy_params, key, hfo_features)` when
    `policy_params` is given (a learned policy's weights, traced). Env i's randomness is drawn
    from `fold_in(key, episode_ids[i])`, so envs that share an id see the same first start
    and noise (common random numbers: the fit compares candidates on the same episodes).
    Steps until every env has finished its episodes (or `max_steps`, default 1,000 an
    episode), so the batch costs its slowest env: several episodes per env waste less of the
    batch on waiting than one."""
    act = policy if policy_params is None else functools.partial(policy, policy_params)
    max_steps = max_steps or 1000 * episodes_per_env
    reset_key, key = jax.random.split(key)
    keys_of = jax.vmap(jax.random.fold_in, in_axes=(None, 0))
    _, states = jax.vmap(env.reset)(keys_of(reset_key, episode_ids), params)
    num_envs = episode_ids.shape[0]
    ends = jnp.asarray(list(OUTCOMES.values()))

    def running(carry):
        step, _, done, _ = carry
        return (step < max_steps) & jnp.any(done < episodes_per_env)

    def body(carry):
        step, states, done, totals = carry
        features = jax.vmap(lambda s: observe(s)[1])(states)
        env_keys = jax.vmap(jax.random.split)(keys_of(jax.random.fold_in(key, step), episode_ids))
        actions = jax.vmap(act)(env_keys[:, 0], features)
        _, states, _, _, _, info = jax.vmap(env.step)(env_keys[:, 1], states, actions, params)
        counting = done < episodes_per_env
        ended = counting & (info["status"] != task.Status.IN_GAME)
        # As in real HFO, where a trial's last state is never seen: in-trial pairs only.
        in_trial = counting & (info["status"] == task.Status.IN_GAME)
        terms = team_view.terms(
            task.select_features(features), task.select_features(info["hfo_features"])
        )
        outcome = ended[:, None] & (info["status"][:, None] == ends)
        ball_x = task.unnormalize(features[:, task.FEATURE_INDEX["ball_x"]], *task.X_RANGE)
        zone = jax.nn.one_hot(end_zone(ball_x), len(END_ZONE_EDGES) + 1, dtype=jnp.int32)
        added = {
            "outcomes": outcome,
            "cycles": jnp.where(ended, info["episode_cycles"], 0),
            "steps": jnp.where(ended, info["episode_steps"], 0),
            "team_view": jnp.where(in_trial[:, None], terms, 0.0),
            "defense_view": jnp.where(in_trial[:, None], defense_view.terms(features), 0.0),
            "actions": jax.nn.one_hot(actions, task.NUM_ACTIONS, dtype=jnp.int32)
            * counting[:, None],
            "end_zones": outcome[:, :, None] * zone[:, None, :],
        }
        totals = jax.tree.map(lambda t, a: t + a.astype(t.dtype), totals, added)
        return step + 1, states, done + ended, totals

    zeros = jnp.zeros(num_envs, jnp.int32)
    totals = {
        "outcomes": jnp.zeros((num_envs, len(OUTCOMES)), jnp.int32),
        "cycles": zeros,
        "steps": zeros,
        "team_view": jnp.zeros((num_envs, team_view.NUM_TERMS), jnp.float32),
        "defense_view": jnp.zeros((num_envs, defense_view.NUM_TERMS), jnp.float32),
        "actions": jnp.zeros((num_envs, task.NUM_ACTIONS), jnp.int32),
        "end_zones": jnp.zeros((num_envs, len(OUTCOMES), len(END_ZONE_EDGES) + 1), jnp.int32),
    }
    *_, totals = jax.lax.while_loop(running, body, (jnp.int32(0), states, zeros, totals))
    return totals


def broadcast(params, num_envs):
    """`params` of one env repeated over a leading axis of `num_envs` envs."""
    return jax.tree.map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (num_envs, *jnp.shape(x))), params
    )


def check_policy(policy_name):
    """ValueError naming the valid policies unless `policy_name` is one."""
    if policy_name not in POLICIES:
        raise ValueError(f"unknown policy {policy_name!r}; valid: {sorted(POLICIES)}")


def outcomes(
    env, params, policy_name, num_episodes=400, seed=0, episodes_per_env=1, max_steps=None
):
    """The fidelity row (`summarize`) of a named policy over `num_episodes` episodes, played
    `episodes_per_env` after another in each of `num_episodes / episodes_per_env` envs; the
    policy is picked by a traced index (`policy_by_index`), so every policy shares one
    compiled program."""
    check_policy(policy_name)
    if num_episodes % episodes_per_env:
        raise ValueError(
            f"num_episodes={num_episodes} is not a multiple of episodes_per_env={episodes_per_env}"
        )
    num_envs = num_episodes // episodes_per_env
    totals = play(
        jax.random.key(seed),
        env,
        broadcast(params, num_envs),
        policy_by_index,
        jnp.arange(num_envs),
        episodes_per_env,
        max_steps,
        policy_params=jnp.int32(list(POLICIES).index(policy_name)),
    )
    return summarize({name: np.asarray(x).sum(axis=0) for name, x in totals.items()})


def summarize(totals):
    """The fidelity row of pooled episodes (`play`'s totals summed over envs): outcome
    fractions, mean cycles and steps, and the pooled team-view and defence-view sums, action
    counts and end zones."""
    episodes = int(np.sum(totals["outcomes"]))
    fractions = np.asarray(totals["outcomes"]) / max(episodes, 1)
    result = {name: float(f) for name, f in zip(OUTCOMES, fractions, strict=True)}
    result.update(
        episodes=episodes,
        cycles=float(totals["cycles"]) / max(episodes, 1),
        steps=float(totals["steps"]) / max(episodes, 1),
        team_view=[float(v) for v in totals["team_view"]],
        defense_view=[float(v) for v in totals["defense_view"]],
        actions=[int(v) for v in totals["actions"]],
        end_zones={
            name: [int(v) for v in row]
            for name, row in zip(OUTCOMES, totals["end_zones"], strict=True)
        },
    )
    return result


def pool(rows):
    """One row of several rows' episodes: `summarize` of their totals summed."""

    def total(field):
        return np.sum([np.asarray(row[field], np.float64) * row["episodes"] for row in rows], 0)

    return summarize(
        {
            "outcomes": np.rint([total(name) for name in OUTCOMES]),
            "cycles": total("cycles"),
            "steps": total("steps"),
            "team_view": np.sum([row["team_view"] for row in rows], axis=0),
            "defense_view": np.sum([row["defense_view"] for row in rows], axis=0),
            "actions": np.sum([row["actions"] for row in rows], axis=0),
            "end_zones": np.sum(
                [[row["end_zones"][name] for name in OUTCOMES] for row in rows], axis=0
            ),
        }
    )


def kickable_runs(able_to_kick):
    """Lengths of the runs of consecutive steps in which the agent could kick, in one
    episode's sequence of booleans: how many cycles a shot or pass keeps the ball."""
    runs, length = [], 0
    for kickable in able_to_kick:
        if kickable:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    return runs + ([length] if length else [])
