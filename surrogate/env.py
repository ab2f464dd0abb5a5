"""The 2v2 half-field soccer surrogate in gymnax 1.0's functional shape.

`obs, state = env.reset(key, params)`;
`obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)`.
One step is one agent decision: one 100 ms cycle, or `task.NOOP_HOLD_STEPS` cycles for NOOP.
Episodes reset automatically; `info["final_observation"]` holds the last observation of the
episode that just ended. Every function jits and vmaps over keys, states, actions and params.
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from otlpp_jax import task
from surrogate import (
    actions,
    controllers,
    defense,
    features,
    gating,
    physics,
    rules,
    styles,
    teammate,
)
from surrogate.defense import FITTED_DEFENSE, DefenseParams
from surrogate.features import AGENT, DEFENDER, GOALIE

NUM_PLAYERS = 4
MAX_UNTOUCHED = 100  # bin/HFO --untouched-time
MAX_CYCLES = 1000  # bin/HFO --frames-per-trial


@struct.dataclass
class EnvParams:
    """Everything that varies between envs of one batch: the teammate, the defence, how the
    agent's actions behave, and the rules."""

    style: styles.TeammateStyle
    defense: DefenseParams = FITTED_DEFENSE
    agent: actions.ActionParams = actions.FITTED_ACTIONS
    max_untouched: int = MAX_UNTOUCHED
    max_cycles: int = MAX_CYCLES


@struct.dataclass
class EnvState:
    """The world: players are (agent, teammate, goalie, defender) on the leading axis."""

    pos: jax.Array  # (4, 2) metres
    vel: jax.Array  # (4, 2) metres per cycle
    body: jax.Array  # (4,) radians
    stamina: jax.Array  # (4,)
    ball_pos: jax.Array  # (2,)
    ball_vel: jax.Array  # (2,)
    cycle: jax.Array  # cycles since the trial started
    steps: jax.Array  # agent decisions since the trial started
    untouched: jax.Array  # cycles since a player was last within kickable distance
    take_time: jax.Array  # cycles a defender has held the ball
    frozen: jax.Array  # (2,) cycles the goalie and defender still stand after a tackle
    dribbling: jax.Array  # (2,) cycles the agent and teammate still run after a dribble kick
    last_action_ok: jax.Array  # the last action was possible (HFO's feature 22)
    # The teammate's decision, kept while it holds the ball so that a shot or pass of several
    # kicks is one decision (`teammate.teammate_command`):
    mate_draw: jax.Array  # its pass draw
    mate_shooting: jax.Array  # it began a shot
    # The agent's last safe shot course (`actions.shoot_target`); kept across trials, as the
    # agent's process is.
    shot_memory: jax.Array  # (3,): its target and first speed


def _check_key(key):
    """Eager check that `key` is one PRNG key (raw uint32[2] or a typed key scalar)."""
    if isinstance(key, jax.core.Tracer):
        return
    typed = isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
    shape, dtype = (key.shape, key.dtype) if typed else (np.shape(key), np.asarray(key).dtype)
    if (typed and shape != ()) or (not typed and (shape != (2,) or dtype != np.uint32)):
        raise ValueError(
            f"expected one PRNG key (jax.random.key(seed), or PRNGKey(seed) of shape (2,) "
            f"uint32), got shape {shape} dtype {dtype}; vmap over a batch of keys instead"
        )


def _check_action(action):
    """Eager check that `action` is in 0..NUM_ACTIONS-1; under jit it is clamped instead."""
    if isinstance(action, jax.core.Tracer):
        return
    values = np.asarray(action)
    if not np.issubdtype(values.dtype, np.integer) or np.any(
        (values < 0) | (values >= task.NUM_ACTIONS)
    ):
        raise ValueError(
            f"action {action!r} is not a valid action: expected an integer in "
            f"0..{task.NUM_ACTIONS - 1} ({', '.join(a.name for a in task.Action)})"
        )


def observe(state):
    """The 24 HFO features and the paper's 12-feature observation of `state`."""
    hfo = features.hfo_features(
        state.pos, state.body, state.ball_pos, state.stamina, state.last_action_ok
    )
    return task.select_features(hfo), hfo


def _simulate_cycle(key, state, agent_action, params):
    """One cycle: every player's command, kicks, movement, then the referee."""
    kick_key, move_key, draw_key, tackle_key, catch_key = jax.random.split(key, 5)
    ends = controllers.dribble_runs_end(
        state.pos, state.vel, state.body, state.ball_pos, state.ball_vel
    )
    state = state.replace(dribbling=jnp.where(ends, 0, state.dribbling))
    defenders = jnp.array([GOALIE, DEFENDER])
    points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    # The best shot depends on the ball, the defenders and the kicker (the attacker nearer the
    # ball): one search serves both shooters, run only where one of them has the ball
    # (`gating.where_needed`).
    attacker_distances = physics.norm(state.ball_pos - state.pos[:2])
    kicker = jnp.argmin(attacker_distances)
    courses = gating.where_needed(
        jnp.any(attacker_distances <= task.KICKABLE_AREA),
        controllers.shot_courses,
        state.ball_pos,
        state.ball_vel,
        physics.kick_accel(state.pos[kicker], state.body[kicker], state.ball_pos),
        state.pos[defenders],
        state.vel[defenders],
        state.body[defenders],
        defense.REACH_RADII,
    )
    shot = controllers.best_course(*courses)
    # The goalie's catch is carried out as it arrives; an agent that hears it first takes
    # play for stopped (`actions.in_stopped_play`).
    catches = rules.goalie_catches(state.pos[GOALIE], state.ball_pos) & (state.frozen[0] == 0)
    heard = catches & (jax.random.uniform(catch_key) < rules.CATCH_HEARD)
    agent_action, one_kick = actions.in_stopped_play(
        agent_action, heard, shot[2] > 0.0, state.dribbling[0] > 0
    )
    shot_course, shot_memory = actions.shoot_target(agent_action, state, courses)
    agent = actions.agent_command(
        agent_action, state, points, cycles, shot_course, params.agent, one_kick
    )
    mate = teammate.teammate_command(state, params.style, points, cycles, shot)
    goalie = defense.goalie_command(state, params.defense, points, cycles)
    defender = defense.defender_command(state, params.defense, points, cycles)
    hold_kick, holds = defense.defender_hold(state)
    tackling, tackled, foul, push = defense.tackles(tackle_key, state, cycles)
    # A tackler, a catching goalie, a defender kicking (and a frozen player) neither turns
    # nor dashes this cycle.
    still = (
        jnp.zeros(NUM_PLAYERS, bool)
        .at[defenders]
        .set((state.frozen > 0) | tackling | jnp.stack([catches, holds]))
    )
    command = physics.Command(
        turn=jnp.where(still, 0.0, jnp.stack([agent[0], mate[0], goalie[0], defender[0]])),
        dash=jnp.where(still, 0.0, jnp.stack([agent[1], mate[1], goalie[1], defender[1]])),
        kick=jnp.stack([agent[2], mate[2], jnp.zeros(2), hold_kick]),
        kicks=jnp.stack([agent[3], mate[3], False, holds]),
        dash_dir=jnp.stack([agent[5], mate[6], jnp.zeros(()), defender[2]]),
    )
    ball_vel = physics.apply_kicks(
        kick_key, command, state.pos, state.body, state.ball_pos, state.ball_vel, push
    )
    # The agent's run goes on only while it keeps asking for DRIBBLE (an intention not
    # executed last cycle is finished).
    keeps_dribbling = jnp.stack([agent_action == task.Action.SHORT_DRIBBLE, True])
    dribbling = jnp.where(
        jnp.stack([agent[4], mate[5] > 0]),
        jnp.stack([jnp.asarray(controllers.DRIBBLE_RUN_CYCLES), mate[5]]),
        jnp.where(keeps_dribbling, jnp.maximum(state.dribbling - 1, 0), 0),
    )
    frozen = jnp.where(
        tackling & ~(foul & tackled), defense.TACKLE_CYCLES, jnp.maximum(state.frozen - 1, 0)
    )
    catch_pos, catch_body = rules.catch_position(state.pos[GOALIE], state.ball_pos)
    pos = state.pos.at[GOALIE].set(jnp.where(catches, catch_pos, state.pos[GOALIE]))
    vel = state.vel.at[GOALIE].set(jnp.where(catches, 0.0, state.vel[GOALIE]))
    body = state.body.at[GOALIE].set(jnp.where(catches, catch_body, state.body[GOALIE]))
    pos, vel, body, stamina, ball_pos, ball_vel = physics.move(
        move_key, command, pos, vel, body, state.stamina, state.ball_pos, ball_vel
    )
    cycle = state.cycle + 1
    status, take_time, untouched = rules.referee(
        state.ball_pos,
        ball_pos,
        pos,
        state.take_time,
        state.untouched,
        cycle,
        params.max_untouched,
        params.max_cycles,
    )
    state = state.replace(
        pos=pos,
        vel=vel,
        body=body,
        stamina=stamina,
        ball_pos=ball_pos,
        ball_vel=ball_vel,
        cycle=cycle,
        take_time=take_time,
        frozen=frozen,
        dribbling=dribbling,
        untouched=untouched,
        mate_draw=jnp.where(mate[3], state.mate_draw, jax.random.uniform(draw_key)),
        mate_shooting=mate[3] & mate[4],
        shot_memory=shot_memory,
    )
    return state, status


class HalfField2v2:
    """HFO 2v2: the agent and a scripted teammate against a scripted goalie and defender."""

    num_actions = task.NUM_ACTIONS
    observation_shape = (task.NUM_FEATURES,)

    # Stateless: every instance is the same env, so jit caches keyed on it are shared.
    def __eq__(self, other):
        return type(other) is type(self)

    def __hash__(self):
        return hash(type(self))

    def reset(self, key, params):
        """A new trial, its players facing random ways: (obs, state)."""
        _check_key(key)
        return self._reset(key, params)

    def _reset(self, key, params, body=None):
        """A trial's start; every player faces a random way, or as `body` (radians) says:
        rcssserver's trial reset (`Player::place`) moves the players and keeps their bodies
        turned as the last trial left them."""
        place_key, body_key, draw_key = jax.random.split(key, 3)
        ball, pos = rules.initial_positions(place_key)
        if body is None:
            body = jax.random.uniform(body_key, (NUM_PLAYERS,), minval=-jnp.pi, maxval=jnp.pi)
        state = EnvState(
            pos=pos,
            vel=jnp.zeros((NUM_PLAYERS, 2)),
            body=body,
            stamina=jnp.full((NUM_PLAYERS,), physics.STAMINA_MAX, jnp.float32),
            ball_pos=ball,
            ball_vel=jnp.zeros(2),
            cycle=jnp.zeros((), jnp.int32),
            steps=jnp.zeros((), jnp.int32),
            untouched=jnp.zeros((), jnp.int32),
            take_time=jnp.zeros((), jnp.int32),
            frozen=jnp.zeros((2,), jnp.int32),
            dribbling=jnp.zeros((2,), jnp.int32),
            last_action_ok=jnp.ones((), bool),
            mate_draw=jax.random.uniform(draw_key),
            mate_shooting=jnp.zeros((), bool),
            shot_memory=jnp.array([*task.GOAL_CENTRE, physics.BALL_SPEED_MAX], jnp.float32),
        )
        return observe(state)[0], state

    def step(self, key, state, action, params):
        """One agent decision; resets automatically when the trial ends, the players
        turned as the trial left them (as rcssserver's trial reset does).

        An action outside 0..10 raises a ValueError when called eagerly; under jit it is
        clamped into range.
        """
        _check_key(key)
        _check_action(action)
        return self._step(key, state, action, params)

    def _step(self, key, state, action, params):
        step_key, reset_key = jax.random.split(key)
        action = jnp.clip(jnp.asarray(action, jnp.int32), 0, task.NUM_ACTIONS - 1)
        kickable = physics.norm(state.ball_pos - state.pos[AGENT]) <= task.KICKABLE_AREA
        resolved = task.resolve_action(action, kickable)
        is_kick = jnp.isin(action, jnp.asarray(task.KICK_ACTIONS))
        num_cycles = jnp.where(resolved == task.Action.NOOP, task.NOOP_HOLD_STEPS, 1)
        state = state.replace(last_action_ok=~is_kick | kickable, steps=state.steps + 1)

        # The decision's cycle, then (for NOOP) the cycles it is held for, where the agent
        # idles and its kick searches are skipped (`gating.where_needed` in
        # `actions.agent_command`). One loop body for both: the cycle is compiled once.
        def holding(carry):
            i, _, _, status = carry
            return (i < num_cycles) & (status == task.Status.IN_GAME)

        def run_cycle(carry):
            i, cycle_key, world, _ = carry
            cycle_key, sub = jax.random.split(cycle_key)
            agent_action = jnp.where(i == 0, resolved, task.Action.NOOP)
            world, status = _simulate_cycle(sub, world, agent_action, params)
            return i + 1, cycle_key, world, status

        start = (jnp.zeros((), jnp.int32), step_key, state, jnp.int32(task.Status.IN_GAME))
        cycles_run, _, state, status = jax.lax.while_loop(holding, run_cycle, start)
        obs, hfo = observe(state)

        done = status != task.Status.IN_GAME
        truncated = (status == task.Status.OUT_OF_TIME) & (state.cycle >= params.max_cycles)
        terminated = done & ~truncated
        reset_obs, reset_state = self._reset(reset_key, params, body=state.body)
        next_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, state)
        next_state = next_state.replace(shot_memory=state.shot_memory)
        next_obs = jnp.where(done, reset_obs, obs)
        info = {
            "status": status,
            "hfo_features": hfo,
            "final_observation": obs,
            "cycles": cycles_run,
            "episode_cycles": state.cycle,
            "episode_steps": state.steps,
        }
        return next_obs, next_state, task.reward(status), terminated, truncated, info


def make(style="agent2d"):
    """`env, params = make("agent2d")`, or `make(TeammateStyle(...))` for any teammate."""
    if isinstance(style, str):
        style = styles.style_by_name(style)
    styles.validate(style)
    return HalfField2v2(), EnvParams(style=style)
