"""The agent's 11 actions (`task.Action`) as one-cycle controllers over kick, dash and turn;
shots and passes are agent2d's smart kicks (up to three kicks, `controllers.smart_kick`).

Kick actions without the ball were already replaced by `task.resolve_action`; NOOP idles (the
env holds it for `task.NOOP_HOLD_STEPS` cycles).
"""

import jax.numpy as jnp
from flax import struct

from otlpp_jax import task
from surrogate import controllers, fitted, gating, physics
from surrogate.features import AGENT, GOALIE, OPPONENTS, TEAMMATE

A = task.Action
PASS_END_SPEED = 1.5  # HFO's PASS: agent2d's forced pass arrives at 1.5 m/cycle
MOVE_DISTANCE = 10.0
# The agent's ShootGenerator searches whenever it can kick this near the goal (DRIBBLE's
# doShoot, the intercept neck: consider_shot_distance), and on every SHOOT.
SHOT_SEARCH_DISTANCE = 30.0


@struct.dataclass
class ActionParams:
    """How HFO's high-level kick actions behave for the agent (agent2d's behaviours,
    simplified); metres and cycles."""

    # When DRIBBLE_TO's kick search finds no kick, its kick leaves the ball this far in front
    # after the kick and dashes (Body_Dribble2008::doKickDashes).
    long_dribble_ahead: float = controllers.DRIBBLE_TRAP_AHEAD
    # Metres of room HFO's dribble keeps from defenders beyond agent2d's own check (0).
    dribble_safety: float = 0.0


# Valid range of every ActionParams field (the box the fit searches).
ACTION_BOUNDS = {
    "long_dribble_ahead": (0.2, 1.0),
    "dribble_safety": (-2.0, 6.0),
}
# The agent's actions as in real HFO: as designed, with the committed fit.
FITTED_ACTIONS = ActionParams().replace(**fitted.values().get("actions", {}))


def shoot_target(action, state, courses):
    """(the course HFO's SHOOT kicks for this cycle, the agent's `shot_memory` after it; each
    (target x, target y, first speed)), from this cycle's `controllers.shot_courses`. With a
    safe course SHOOT kicks for the best one; with none, for the first safe course of the
    last search that found one: Agent::doSmartKick dereferences min_element of an empty
    course list, which reads the vector's stale first element. The agent's process, and so
    the memory, lasts across trials. On real base x chaser's unsafe shots the kick crosses
    the line a median 0.9 m from the remembered course and 2.5 m from the safest one (75
    shots, 2026-12-18)."""
    targets, speeds, margins, _ = courses
    best_target, best_speed, _ = controllers.best_course(*courses)
    best = jnp.append(best_target, best_speed)
    first_target, first_speed, any_safe = controllers.first_safe_course(targets, speeds, margins)
    first_safe = jnp.append(first_target, first_speed)
    me = state.pos[AGENT]
    kickable = physics.norm(state.ball_pos - me) <= task.KICKABLE_AREA
    near_goal = physics.norm(jnp.array(task.GOAL_CENTRE) - me) <= SHOT_SEARCH_DISTANCE
    searched = kickable & (near_goal | (action == A.SHOOT))
    memory = jnp.where(searched & any_safe, first_safe, state.shot_memory)
    return jnp.where(any_safe, best, memory), memory


def in_stopped_play(action, heard_catch, safe_shot, running):
    """(the action the agent carries out, whether its shot is one full kick) in a cycle it
    heard the goalie's catch first (`rules.CATCH_HEARD`), its world model in
    goalie_catch_ball mode. DRIBBLE's action chain cancels its dribble and its hold there
    (Bhv_ChainAction), so doPreprocess's Bhv_StrictCheckShoot kick stands: with a safe course
    a shot, which out of play on ShootGenerator keeps within one kick's speed (a single kick
    at full power); else its dribble run's dash (`running`, the queued intention) or nothing.
    In real helios x dribbler 19 of the agent's 21 goals came so, 17 of them kicks at power
    100 (200 episodes, agent2d's debug log, 2026-12-24). The other actions do not look at
    the play mode."""
    dribbles = heard_catch & (action == A.SHORT_DRIBBLE)
    one_kick = dribbles & safe_shot
    return jnp.where(one_kick, A.SHOOT, jnp.where(dribbles & ~running, A.NOOP, action)), one_kick


def _kick_command(action, state, intercept_cycles, shot_course, running, one_kick, params):
    """(kick velocity, kicks, dribble kick, walks with the ball, walking turn, walking dash)
    of a kick action (SHOOT to PASS, the ball in reach; `task.resolve_action` replaced the
    others): the searches behind HFO's SHOOT, DRIBBLE, DRIBBLE_TO and PASS. `running`: the
    agent runs after its dribble kick instead of kicking; `one_kick`: its shot is one full
    kick (`in_stopped_play`)."""
    pos, ball = state.pos, state.ball_pos
    me, mate = pos[AGENT], pos[TEAMMATE]
    opponents = pos[jnp.array(OPPONENTS)]

    # HFO's DRIBBLE never shoots: its doPreprocess may kick for a shot (or a force kick), but
    # the short dribble of its action chain comes after and replaces that command (rcsc's
    # ActionEffector keeps the last body command).
    shot = physics.unit(physics.heading(shot_course[:2] - ball)) * shot_course[2]
    defenders = jnp.array(OPPONENTS)
    dribbler = (me, state.vel[AGENT], state.body[AGENT])
    defence = (opponents, state.vel[defenders], state.body[defenders])
    # With a defender at the ball next cycle, DRIBBLE_TO does not dash (canKickAfterDash).
    threatened = controllers.defence_threatens(
        me,
        ball + state.ball_vel,
        *defence,
        defenders == GOALIE,
        intercept_cycles[defenders],
        state.frozen > 0,  # a tackler stands frozen
    )
    hold = controllers.hold_kick(
        me, state.vel[AGENT], state.body[AGENT], ball, state.ball_vel, opponents
    )
    # DRIBBLE_TO's kick: the one keeping the ball for the most dashes (doKickDashesWithBall).
    keeps, keep_kick = controllers.keep_dribble_kick(
        me,
        state.vel[AGENT],
        state.body[AGENT],
        ball,
        state.ball_vel,
        opponents,
        defenders == GOALIE,
    )
    goal = jnp.array(task.GOAL_CENTRE)
    # DRIBBLE_TO the goal dodges an opponent in its way (Body_Dribble2008's dodge).
    dribble_to, avoid_kicks, avoid_angle = controllers.dodge_target(
        me, state.body[AGENT], goal, opponents
    )
    to_target = physics.heading(dribble_to - me)
    # HFO's DRIBBLE is agent2d's action chain with dribbles only: with no safe dribble worth
    # more than the ball where it is, the chain holds the ball (its default HoldBall).
    short_kick, short_dribbles = controllers.short_dribble(
        dribbler, ball, state.ball_vel, defence, params.dribble_safety
    )
    holds = ~short_dribbles
    kicks = jnp.stack(
        [
            shot,
            jnp.where(holds, hold, short_kick),
            jnp.select(
                [avoid_kicks, keeps],
                [
                    controllers.avoid_kick(
                        me, state.vel[AGENT], state.body[AGENT], ball, avoid_angle
                    ),
                    keep_kick,
                ],
                controllers.close_dribble_kick(
                    me, state.vel[AGENT], ball, to_target, params.long_dribble_ahead
                ),
            ),
            controllers.kick_velocity(ball, mate, PASS_END_SPEED),
        ]
    )
    # DRIBBLE_TO (Body_Dribble2008) walks the ball to its target at its feet, kicking only
    # when its turn or dash that way would leave the ball out of reach, or to avoid.
    dribble_turn, dribble_dash = controllers.go_to(
        me, state.vel[AGENT], state.body[AGENT], dribble_to
    )
    walks = (
        (action == A.LONG_DRIBBLE)
        & ~avoid_kicks
        & ~((dribble_dash > 0.0) & threatened)
        & controllers.keeps_ball(
            me, state.vel[AGENT], state.body[AGENT], dribble_dash, ball, state.ball_vel
        )
    )
    is_kick = (action <= A.PASS) & ~running & ~walks
    kind = jnp.minimum(action, A.PASS)
    # A smart kick that must reach none of its speed (fraction 0) kicks once, straight away.
    speed_fraction = jnp.select(
        [one_kick, kind == A.SHOOT, kind == A.PASS],
        [0.0, controllers.SHOT_SPEED_FRACTION, controllers.PASS_SPEED_FRACTION],
        0.0,
    )
    kick = controllers.smart_kick(
        me, state.vel[AGENT], state.body[AGENT], ball, state.ball_vel, kicks[kind], speed_fraction
    )
    dribbles = is_kick & (kind == A.SHORT_DRIBBLE) & ~holds
    return kick, is_kick, dribbles, walks, dribble_turn, dribble_dash


def agent_command(
    action, state, intercept_points, intercept_cycles, shot_course, params, one_kick=False
):
    """(turn, dash, kick velocity, kicks, dribble kick, dash direction) of the agent for a
    resolved `action` (traced int); `intercept_points` and `intercept_cycles` every player's
    (`controllers.intercepts`), `shot_course` the course SHOOT kicks for (`shoot_target`), `params`
    ActionParams, `one_kick` whether a shot is one full kick (`in_stopped_play`). The kick
    actions' searches run only for the envs of a batch that chose one (`gating.where_needed`)."""
    pos = state.pos
    me, mate = pos[AGENT], pos[TEAMMATE]
    opponents = pos[jnp.array(OPPONENTS)]
    nearest_opponent = opponents[jnp.argmin(physics.norm(opponents - me))]
    # A dribbler runs after its dribble kick (agent2d's dribble intention) instead of kicking.
    running = (state.dribbling[0] > 0) & (action == A.SHORT_DRIBBLE)
    kick, is_kick, dribbles, walks, dribble_turn, dribble_dash = gating.where_needed(
        action <= A.PASS,
        _kick_command,
        action,
        state,
        intercept_cycles,
        shot_course,
        running,
        jnp.asarray(one_kick),
        params,
    )

    # Movement targets, indexed by action; kick actions and NOOP keep the agent where it is.
    targets = jnp.stack(
        [
            me,
            me,
            me,
            me,
            me,
            intercept_points[AGENT],
            jnp.array(task.GOAL_CENTRE),
            mate,
            controllers.away_from(me, mate, MOVE_DISTANCE),
            nearest_opponent,
            controllers.away_from(me, nearest_opponent, MOVE_DISTANCE),
        ]
    )
    moves = (action >= A.GO_TO_BALL) | running | walks
    target = jnp.where(running, intercept_points[AGENT], targets[action])
    turn, dash = controllers.go_to(me, state.vel[AGENT], state.body[AGENT], target)
    # HFO's GO_TO_BALL is Body_Intercept; a dribbler runs after its ball its own way
    # (agent2d's dribble intention).
    chases = ~running & (action == A.GO_TO_BALL)
    chase_turn, chase_dash, chase_dir = controllers.intercept_command(
        me, state.vel[AGENT], state.body[AGENT], state.ball_pos, state.ball_vel, (turn, dash)
    )
    turn, dash = jnp.where(chases, chase_turn, turn), jnp.where(chases, chase_dash, dash)
    dash_dir = jnp.where(chases, chase_dir, 0.0)
    turn, dash = jnp.where(walks, dribble_turn, turn), jnp.where(walks, dribble_dash, dash)
    return (
        jnp.where(moves, turn, 0.0),
        jnp.where(moves, dash, 0.0),
        kick,
        is_kick,
        dribbles,
        dash_dir,
    )
