"""The scripted defence: an agent2d-like goalie and defender.

The goalie guards the goal mouth on the ball's line and comes out for balls it can reach in
its penalty area; the defender holds a block between ball and goal and attacks any ball it
can reach within a few cycles, or a loose one it reaches about as soon as the attackers.
Neither kicks: a defender holding the ball ends the trial (CAPTURED_BY_DEFENSE, see `rules`).
"""

import jax.numpy as jnp
from flax import struct

from otlpp_jax import task
from surrogate import controllers, fitted, physics, rules
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE

GOALIE_MAX_Y = task.GOAL_HALF_WIDTH - 0.5
# How far each defender (goalie, defender) reaches for the ball: catch area, kickable area.
REACH_RADII = jnp.array([rules.GOALIE_CATCH_AREA, task.KICKABLE_AREA])


@struct.dataclass
class DefenseParams:
    """How the defence plays (agent2d's RoleCenterBack and RoleGoalie, simplified)."""

    block_fraction: float = 0.4  # formation: this far along the ball's way to goal...
    block_max_x: float = 47.5  # ...but no deeper than this
    press_cycles: float = 3.0  # the defender attacks any ball it reaches within this many cycles
    chase_slack: float = 3.0  # ...or a loose ball it reaches at most this much after attackers
    goalie_line_x: float = 49.8  # the goalie guards on this line...
    goalie_pivot_x: float = 59.5  # ...where it meets the line from this point behind goal to ball
    goalie_slack: float = 2.0  # the goalie comes out unless attackers are this much faster


# The defence real HFO's base goalie and defender play: as designed, with the committed fit.
FITTED_DEFENSE = DefenseParams().replace(**fitted.values().get("defense", {}))
# Valid range of every DefenseParams field (the box the fit searches).
DEFENSE_BOUNDS = {
    "block_fraction": (0.1, 0.8),
    "block_max_x": (40.0, 52.0),
    "press_cycles": (0.0, 10.0),
    "chase_slack": (-3.0, 8.0),
    "goalie_line_x": (47.0, 52.0),
    "goalie_pivot_x": (53.0, 65.0),
    "goalie_slack": (-3.0, 6.0),
}


def goalie_command(state, params, intercept_points, reach_cycles):
    """The goalie's (turn, dash): guard the line between the ball and goal, or come out."""
    ball = state.ball_pos
    share = (params.goalie_pivot_x - params.goalie_line_x) / jnp.maximum(
        params.goalie_pivot_x - ball[0], 1.0
    )
    guard_y = jnp.clip(ball[1] * share, -GOALIE_MAX_Y, GOALIE_MAX_Y)
    guard = jnp.stack([params.goalie_line_x, guard_y])
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    comes_out = rules.in_penalty_area(intercept_points[GOALIE]) & (
        attackers_reach > reach_cycles[GOALIE] - params.goalie_slack
    )
    target = jnp.where(comes_out, intercept_points[GOALIE], guard)
    return controllers.go_to(
        state.pos[GOALIE], state.vel[GOALIE], state.body[GOALIE], target, physics.MAX_POWER
    )


def defender_command(state, params, intercept_points, reach_cycles):
    """The defender's (turn, dash): attack a ball it can reach soon, else hold its block."""
    goal = jnp.array(task.GOAL_CENTRE)
    ball = state.ball_pos
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    attacks = (reach_cycles[DEFENDER] <= params.press_cycles) | (
        (reach_cycles[DEFENDER] <= reach_cycles[GOALIE])
        & (reach_cycles[DEFENDER] < attackers_reach + params.chase_slack)
    )
    block = ball + (goal - ball) * params.block_fraction
    block = block.at[0].set(jnp.minimum(block[0], params.block_max_x))
    target = jnp.where(attacks, intercept_points[DEFENDER], block)
    me = state.pos[DEFENDER]
    return controllers.go_to(me, state.vel[DEFENDER], state.body[DEFENDER], target)
