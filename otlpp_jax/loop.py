"""The one interaction loop shared by from-scratch DQN, PLASTIC-Policy and OTLPP.

One step function, two actors (static, chosen at trace time):

- `"dqn"`: epsilon-greedy on the learner's online params (Fig. 1 line 6, Fig. 3 line 21),
  the transition (s, a, r, s', terminated) added to replay with the true s', and
  `gradient_steps` updates every `train_frequency` steps once `learning_starts` transitions
  are stored (`learn`: a `lax.cond` gate);
- `"plastic"`: the greedy action of the library policy with the highest belief (Fig. 1
  `SelectAction`), then `UpdateBeliefs` on (s, s') for the whole stacked library.

`scan` runs it for a fixed number of steps with per-step metrics (PureJaxRL's shape);
`run_until` runs it under `lax.while_loop` until a predicate on the carry holds (OTLPP's
identification phase). Both are pure and vmappable over seeds: the step counter, replay
position and size depend only on the number of steps, so under `jax.vmap` over seeds the
learning gate stays one `lax.cond` rather than a select that computes every update.

Episodes reset automatically inside the env; s' is `info["final_observation"]` on the step
that ends an episode, so neither replay nor beliefs ever see a pair that crosses a reset.
This module knows no environment: it takes any gymnax-style `env` and its `env_params`.
"""

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from otlpp_jax import beliefs as beliefs_lib
from otlpp_jax import dqn, replay, task

ACTORS = ("dqn", "plastic")


@struct.dataclass
class LoopState:
    """The scan carry. Fields an actor does not use are None (empty pytrees).

    `step` counts env steps taken by this loop (the epsilon clock); `games` and `goals`
    count episodes ended so far and how many of them were goals.
    """

    key: jax.Array
    env_state: Any
    obs: jax.Array
    step: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    games: jax.Array
    goals: jax.Array
    train_state: dqn.TrainState | None = None
    buffer_state: replay.BufferState | None = None
    beliefs: jax.Array | None = None


@struct.dataclass
class StepMetrics:
    """Per-step outputs. `episode_return`/`episode_length` are those of the episode that
    ended at this step (0 where `done` is False); `goal` is done with status GOAL; `loss` is
    the TD loss of this step's update (0 without one); `epsilon` the exploration rate used (0
    for "plastic", which acts greedily); `policy` and `beliefs` are the
    PLASTIC-Policy choice and the beliefs after this step's update (-1 / None for "dqn")."""

    reward: jax.Array
    done: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    status: jax.Array
    goal: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    loss: jax.Array
    epsilon: jax.Array
    policy: jax.Array
    beliefs: jax.Array | None = None
    obs: jax.Array | None = None
    next_obs: jax.Array | None = None


def make_buffer(config: dqn.DQNConfig):
    """The learner's replay buffer for `config` (capacity, batch, learning_starts)."""
    return replay.make_buffer(config.buffer_size, config.batch_size, config.learning_starts)


def learn(train_state, buffer_state, key, step, config: dqn.DQNConfig):
    """After env step `step`'s transition is stored: `config.gradient_steps` `dqn.update`s on
    batches drawn from `key` if `learning_starts` transitions are stored and `step + 1` is a
    multiple of `train_frequency`; returns (train state, mean loss or 0 without updates)."""
    buffer = make_buffer(config)
    gate = buffer.can_sample(buffer_state) & ((step + 1) % config.train_frequency == 0)

    def one_update(train_state, key):
        return dqn.update(train_state, buffer.sample(buffer_state, key), config)

    def updates(train_state):
        if config.gradient_steps == 1:  # the paper's: the update as it is, on `key`
            return one_update(train_state, key)
        keys = jax.random.split(key, config.gradient_steps)
        train_state, losses = jax.lax.scan(one_update, train_state, keys)
        return train_state, jnp.mean(losses)

    def skip(train_state):
        return train_state, jnp.zeros((), jnp.float32)

    return jax.lax.cond(gate, updates, skip, train_state)


def init(key, env, env_params, *, train_state=None, buffer_state=None, beliefs=None):
    """A loop carry at a fresh episode (`key` is consumed: split for the reset and the loop)."""
    reset_key, loop_key = jax.random.split(key)
    obs, env_state = env.reset(reset_key, env_params)
    zero_i = jnp.zeros((), jnp.int32)
    return LoopState(
        key=loop_key,
        env_state=env_state,
        obs=jnp.asarray(obs, jnp.float32),
        step=zero_i,
        episode_return=jnp.zeros((), jnp.float32),
        episode_length=zero_i,
        games=zero_i,
        goals=zero_i,
        train_state=train_state,
        buffer_state=buffer_state,
        beliefs=beliefs,
    )


def make_step(
    config: dqn.DQNConfig,
    env,
    env_params,
    *,
    actor="dqn",
    library=None,
    eta=beliefs_lib.ETA,
    sigma=beliefs_lib.SIGMA,
    record=False,
):
    """`step(state) -> (state, StepMetrics)`: one env step of `actor` (see the module doc).

    `library` (a `library.Library`) is needed for "plastic"; `record` adds (s, s') to the
    metrics (LearnAboutPriorTeammate's Data, Fig. 1 line 10).
    """
    if actor not in ACTORS:
        raise ValueError(f"actor must be one of {ACTORS}; got {actor!r}")
    if actor == "plastic" and library is None:
        raise ValueError('actor="plastic" needs a library')
    buffer = make_buffer(config)

    def step(state: LoopState):
        key, act_key, env_key, sample_key = jax.random.split(state.key, 4)
        if actor == "plastic":
            eps = jnp.zeros((), jnp.float32)
            policy = beliefs_lib.select_policy(state.beliefs).astype(jnp.int32)
            action = dqn.greedy(library.policy(policy), state.obs)
        else:
            eps = dqn.epsilon(state.step, config)
            policy = jnp.int32(-1)
            action = dqn.act(act_key, state.train_state.params, state.obs, eps)

        next_obs, env_state, reward, terminated, truncated, info = env.step(
            env_key, state.env_state, action, env_params
        )
        next_obs = jnp.asarray(next_obs, jnp.float32)
        reward = jnp.asarray(reward, jnp.float32)
        terminated = jnp.asarray(terminated, bool)
        truncated = jnp.asarray(truncated, bool)
        done = terminated | truncated
        true_next = jnp.where(done, jnp.asarray(info["final_observation"], jnp.float32), next_obs)

        train_state, buffer_state, new_beliefs = state.train_state, state.buffer_state, None
        loss = jnp.zeros((), jnp.float32)
        if actor == "plastic":
            new_beliefs = beliefs_lib.update_beliefs(
                state.beliefs, library.team_models, state.obs, true_next, eta=eta, sigma=sigma
            )
        else:
            transition = replay.Transition(
                obs=state.obs,
                action=action,
                reward=reward,
                next_obs=true_next,
                terminated=terminated,
            )
            buffer_state = buffer.add(state.buffer_state, transition)
            train_state, loss = learn(train_state, buffer_state, sample_key, state.step, config)

        episode_return = state.episode_return + reward
        episode_length = state.episode_length + 1
        status = jnp.asarray(info["status"], jnp.int32)
        goal = done & (status == task.Status.GOAL)
        metrics = StepMetrics(
            reward=reward,
            done=done,
            terminated=terminated,
            truncated=truncated,
            status=status,
            goal=goal,
            episode_return=jnp.where(done, episode_return, 0.0),
            episode_length=jnp.where(done, episode_length, 0),
            loss=loss,
            epsilon=eps,
            policy=policy,
            beliefs=new_beliefs,
            obs=state.obs if record else None,
            next_obs=true_next if record else None,
        )
        new_state = LoopState(
            key=key,
            env_state=env_state,
            obs=next_obs,
            step=state.step + 1,
            episode_return=jnp.where(done, 0.0, episode_return),
            episode_length=jnp.where(done, 0, episode_length),
            games=state.games + done.astype(jnp.int32),
            goals=state.goals + goal.astype(jnp.int32),
            train_state=train_state,
            buffer_state=buffer_state,
            beliefs=new_beliefs if actor == "plastic" else state.beliefs,
        )
        return new_state, metrics

    return step


def scan(step, state, num_steps):
    """Run `step` `num_steps` times: (final state, StepMetrics stacked on a leading axis)."""
    return jax.lax.scan(lambda carry, _: step(carry), state, None, length=num_steps)


def run_until(step, state, stop):
    """Run `step` until `stop(state)` is True (checked before every step): the final state.

    Under vmap the loop runs until every seed has stopped; a stopped seed's carry is frozen.
    """
    return jax.lax.while_loop(lambda s: ~stop(s), lambda s: step(s)[0], state)


def init_learner(key, config: dqn.DQNConfig, env, env_params, params=None):
    """A "dqn"-actor carry: a fresh DQN (or one starting from `params`), an empty replay
    buffer, a fresh episode. `key` is split for the network init and the loop."""
    init_key, loop_key = jax.random.split(key)
    train_state = dqn.init(init_key, config, params=params)
    buffer_state = make_buffer(config).init(replay.example_transition(config.num_features))
    return init(loop_key, env, env_params, train_state=train_state, buffer_state=buffer_state)


@struct.dataclass
class TrainOutput:
    """A DQN training run: the final train state and per-step metrics (leading step axis)."""

    train_state: dqn.TrainState
    metrics: StepMetrics


def train_dqn(key, config: dqn.DQNConfig, env, env_params, num_steps, *, params=None, record=False):
    """A fresh DQN (or one from `params`) learning in `env` for `num_steps` env steps: the
    from-scratch baseline, LearnAboutPriorTeammate (`record=True`) and OTLPP's learning phase."""
    step = make_step(config, env, env_params, actor="dqn", record=record)
    state = init_learner(key, config, env, env_params, params=params)
    state, metrics = scan(step, state, num_steps)
    return TrainOutput(train_state=state.train_state, metrics=metrics)


@struct.dataclass
class EvalResult:
    """Greedy evaluation: `goals` of `games` played (`goal_fraction` = goals / games)."""

    goal_fraction: jax.Array
    goals: jax.Array
    games: jax.Array
    steps: jax.Array


def make_evaluate(env, env_params, num_games=200, num_envs=25):
    """`evaluate(key, params, env_params=env_params) -> EvalResult`: the goal fraction of greedy
    `params` over exactly `num_games` games (the paper scores snapshots over 200), jitted; pass
    `env_params` to score another teammate with the same compilation.

    `num_envs` envs play in parallel (vmapped); env i plays a fixed quota of games
    (`num_games` split as evenly as possible) and only its first quota games count, so short
    games are not over-represented as they would be by counting the first N to finish.
    vmappable over keys and over stacked params (snapshots or seeds).
    """
    for name, value in (("num_games", num_games), ("num_envs", num_envs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1; got {value!r}")
    num_envs = min(num_envs, num_games)
    quota = jnp.asarray(
        [num_games // num_envs + (i < num_games % num_envs) for i in range(num_envs)], jnp.int32
    )
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    @jax.jit
    def evaluate(key, params, env_params=env_params):
        reset_key, key = jax.random.split(key)
        obs, env_state = reset(jax.random.split(reset_key, num_envs), env_params)
        zeros = jnp.zeros((num_envs,), jnp.int32)

        def body(carry):
            key, env_state, obs, games, goals, steps = carry
            key, step_key = jax.random.split(key)
            action = dqn.greedy(params, jnp.asarray(obs, jnp.float32))
            obs, env_state, _, terminated, truncated, info = step(
                jax.random.split(step_key, num_envs), env_state, action, env_params
            )
            counts = (terminated | truncated) & (games < quota)
            goal = counts & (info["status"] == task.Status.GOAL)
            active = games < quota
            return (
                key,
                env_state,
                obs,
                games + counts.astype(jnp.int32),
                goals + goal.astype(jnp.int32),
                steps + active.astype(jnp.int32),
            )

        def running(carry):
            return jnp.any(carry[3] < quota)

        carry = (key, env_state, obs, zeros, zeros, zeros)
        _, _, _, games, goals, steps = jax.lax.while_loop(running, body, carry)
        total_games, total_goals = jnp.sum(games), jnp.sum(goals)
        return EvalResult(
            goal_fraction=total_goals / total_games,
            goals=total_goals,
            games=total_games,
            steps=jnp.sum(steps),
        )

    return evaluate
