"""Shared, compiled-once machinery for the surrogate tests.

Compiling the env step takes seconds on 2 cores, so the whole directory shares a handful of
jitted functions of one batch shape (`BATCH` envs): `step_batch` (vmapped over keys, states,
actions and params), `reset_batch`, `observe_batch` and `policy_batch`. Constructed scenarios
are padded to `BATCH`; rollouts are Python loops over the shared step (no extra compile) and
are cached per (seed, policy, steps).
"""

import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import surrogate
from otlpp_jax import task
from surrogate import calibration, physics, styles
from surrogate import env as env_module

STYLE_NAMES = tuple(surrogate.STYLES)
ENVS_PER_STYLE = 48
BATCH = ENVS_PER_STYLE * len(STYLE_NAMES)  # 240: one batch mixes all five styles
AGENT, TEAMMATE, GOALIE, DEFENDER = 0, 1, 2, 3

# Players far from everything the constructed scenarios put the ball near.
FAR_POSITIONS = ((5.0, -30.0), (5.0, 30.0), (20.0, -30.0), (20.0, 30.0))


@functools.cache
def env():
    return surrogate.make("agent2d")[0]


def _canonical(leaf):
    """Params leaves as the env's batched dtypes: int32 for ints, float32 otherwise."""
    leaf = np.asarray(leaf)
    return leaf.astype(np.int32 if np.issubdtype(leaf.dtype, np.integer) else np.float32)


def stack_params(params_list):
    """EnvParams of a batch: every leaf stacked on a leading axis with canonical dtypes."""
    return jax.tree.map(
        lambda *xs: jnp.asarray(np.stack([_canonical(x) for x in xs])), *params_list
    )


def style_params(name, **overrides):
    """The EnvParams of `make(name)`, with `max_untouched` etc. replaced by `overrides`."""
    return surrogate.make(name)[1].replace(**overrides)


@functools.cache
def mixed_params():
    """BATCH envs: style i (in STYLE_NAMES order) for envs [48 i, 48 (i + 1)), stacked with
    `styles.stack`; the rest of the params are agent2d's defaults."""
    style = styles.stack([surrogate.STYLES[n] for n in STYLE_NAMES])
    style = jax.tree.map(lambda x: jnp.repeat(x, ENVS_PER_STYLE, axis=0), style)
    return stack_params([style_params("agent2d")] * BATCH).replace(style=style)


def style_of_env():
    return np.repeat(np.arange(len(STYLE_NAMES)), ENVS_PER_STYLE)


@functools.cache
def step_batch():
    return jax.jit(jax.vmap(env().step))


def _strong(tree):
    """Drop weak types, so reset states and stepped states share one compiled step.

    (`env.reset` returns a weakly typed `stamina`; the step returns a strong one.)"""
    return jax.tree.map(lambda x: jnp.asarray(x, x.dtype), tree)


@functools.cache
def reset_batch():
    return jax.jit(lambda keys, params: _strong(jax.vmap(env().reset)(keys, params)))


@functools.cache
def observe_batch():
    return jax.jit(jax.vmap(env_module.observe))


POLICY_NAMES = ("uniform", "noop", "scripted", "random")


def _uniform_policy(key, hfo):
    return jax.random.randint(key, (), 0, task.NUM_ACTIONS)


def _policy(index, key, state):
    hfo = env_module.observe(state)[1]
    branches = [_uniform_policy] + [calibration.POLICIES[n] for n in POLICY_NAMES[1:]]
    branches = [lambda k, h, f=f: jnp.asarray(f(k, h), jnp.int32) for f in branches]
    return jax.lax.switch(index, branches, key, hfo)


@functools.cache
def policy_batch():
    """`policy_batch()(index, keys, states) -> actions`, index into POLICY_NAMES."""
    return jax.jit(jax.vmap(_policy, in_axes=(None, 0, 0)))


def make_state(
    ball,
    ball_vel=(0.0, 0.0),
    pos=FAR_POSITIONS,
    body=(0.0, 0.0, 0.0, 0.0),
    cycle=10,
    steps=3,
    untouched=0,
    take_time=0,
    mate_draw=0.5,
    shot_memory=(52.5, 0.0, 3.0),
):
    """One EnvState with the dtypes of `env.reset`'s (players still, full stamina)."""
    return surrogate.EnvState(
        pos=jnp.asarray(pos, jnp.float32),
        vel=jnp.zeros((4, 2), jnp.float32),
        body=jnp.asarray(body, jnp.float32),
        stamina=jnp.full((4,), physics.STAMINA_MAX, jnp.float32),
        ball_pos=jnp.asarray(ball, jnp.float32),
        ball_vel=jnp.asarray(ball_vel, jnp.float32),
        cycle=jnp.asarray(cycle, jnp.int32),
        steps=jnp.asarray(steps, jnp.int32),
        untouched=jnp.asarray(untouched, jnp.int32),
        take_time=jnp.asarray(take_time, jnp.int32),
        frozen=jnp.zeros((2,), jnp.int32),
        dribbling=jnp.zeros((2,), jnp.int32),
        last_action_ok=jnp.ones((), bool),
        mate_draw=jnp.asarray(mate_draw, jnp.float32),
        mate_shooting=jnp.zeros((), bool),
        shot_memory=jnp.asarray(shot_memory, jnp.float32),
    )


def _pad(tree, n):
    """Pad the leading axis of every leaf to BATCH by repeating the first element."""
    return jax.tree.map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[:1], BATCH - n, axis=0)]) if n < BATCH else x,
        tree,
    )


def run_step(states, actions, params=None, keys=None, seed=0):
    """One `step_batch` call on up to BATCH scenarios; returns the step's outputs as NumPy,
    cut back to the scenarios given. `params` is one EnvParams for all or a list of them;
    `keys` defaults to distinct keys from `seed`."""
    n = len(states)
    assert 0 < n <= BATCH
    if params is None:
        params = style_params("agent2d")
    if not isinstance(params, list | tuple):
        params = [params] * n
    if keys is None:
        keys = jax.random.split(jax.random.key(seed), n)
    batch_states = jax.tree.map(lambda *xs: jnp.stack(xs), *states)
    out = step_batch()(
        _pad(keys, n),
        _pad(batch_states, n),
        _pad(jnp.asarray(actions, jnp.int32), n),
        _pad(stack_params(params), n),
    )
    return jax.tree.map(lambda x: np.asarray(x)[:n], out)


@functools.cache
def rollout(seed, policy="scripted", num_steps=300, params=None):
    """BATCH envs (mixed styles unless `params`) for `num_steps` steps of a POLICY_NAMES policy,
    from `reset_batch`. Returns NumPy arrays stacked over time (T, BATCH, ...)."""
    params = mixed_params() if params is None else params
    index = jnp.int32(POLICY_NAMES.index(policy))
    reset_key, key = jax.random.split(jax.random.key(seed))
    obs, state = reset_batch()(jax.random.split(reset_key, BATCH), params)
    first = {"obs": obs, "pos": state.pos, "ball_pos": state.ball_pos}
    keys = jax.random.split(key, (num_steps, 2, BATCH))
    records = []
    for t in range(num_steps):
        actions = policy_batch()(index, keys[t, 0], state)
        obs, state, reward, terminated, truncated, info = step_batch()(
            keys[t, 1], state, actions, params
        )
        records.append(
            {
                "action": actions,
                "obs": obs,
                "reward": reward,
                "terminated": terminated,
                "truncated": truncated,
                "status": info["status"],
                "hfo": info["hfo_features"],
                "final_obs": info["final_observation"],
                "cycles": info["cycles"],
                "state": state,
            }
        )
    stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *records)
    stacked["initial"] = jax.tree.map(np.asarray, first)
    return stacked


@pytest.fixture(scope="session")
def sim():
    """These helpers (`sim.run_step`, `sim.rollout`, `sim.BATCH`, ...), shared by the session.

    A fixture rather than an import: test directories each have a `conftest` module, and
    `sys.modules["conftest"]` names whichever was imported last, so this module is captured
    while it is being imported."""
    return _THIS_MODULE


_THIS_MODULE = sys.modules[__name__]
