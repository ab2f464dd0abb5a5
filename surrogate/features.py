"""HFO's 24 high-level features for the agent, computed as `highlevel_feature_extractor.cpp` does.

Full state (HFO's `--fullstate`): every player is seen, so no feature is ever FEAT_INVALID here.
"""

import functools

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import physics

AGENT, TEAMMATE, GOALIE, DEFENDER = 0, 1, 2, 3
OPPONENTS = (GOALIE, DEFENDER)
# Uniform numbers as HFO assigns them in the paper's setting.
UNIFORM_NUMBERS = jnp.array([11.0, 7.0, 1.0, 2.0])


def _split(intervals, valid, block_low, block_high):
    """HFO's `splitAngles` for one blocker over a fixed-size list of open intervals."""
    low, high = intervals[..., 0], intervals[..., 1]
    overlaps = ~((block_high < low) | (block_low > high))
    kept = jnp.stack([low, jnp.where(overlaps, block_low, high)], axis=-1)
    split = jnp.stack([jnp.where(overlaps, block_high, low), high], axis=-1)
    return (
        jnp.concatenate([kept, split], axis=0),
        jnp.concatenate([valid, valid & overlaps], axis=0),
    )


def largest_open_angle(origin, angle_low, angle_high, opponents, max_distance):
    """HFO's `calcLargestOpenAngle`: widest gap in [low, high] left open by the opponents."""
    intervals = jnp.stack([angle_low, angle_high])[None, :]
    valid = jnp.ones(1, bool)
    for opponent in opponents:
        offset = opponent - origin
        distance = physics.norm(offset)
        half_width = jnp.arctan2(task.KICKABLE_AREA * 0.5, distance)
        angle = physics.heading(offset)
        split, split_valid = _split(intervals, valid, angle - half_width, angle + half_width)
        blocks = distance < max_distance
        intervals = jnp.where(blocks, split, jnp.concatenate([intervals, intervals], 0))
        valid = jnp.where(blocks, split_valid, jnp.concatenate([valid, jnp.zeros_like(valid)]))
    openings = jnp.where(valid, intervals[:, 1] - intervals[:, 0], 0.0)
    return jnp.maximum(0.0, jnp.max(openings))


def goal_opening_angle(origin, opponents):
    """HFO's `calcLargestGoalAngle` from `origin`."""
    top = jnp.array([task.PITCH_HALF_LENGTH, task.GOAL_HALF_WIDTH])
    bottom = jnp.array([task.PITCH_HALF_LENGTH, -task.GOAL_HALF_WIDTH])
    return largest_open_angle(
        origin, physics.heading(bottom - origin), physics.heading(top - origin), opponents, 99999.0
    )


def pass_opening_angle(origin, teammate, opponents):
    """HFO's `calcLargestTeammateAngle`: open angle within 45 degrees of the pass line."""
    angle = physics.heading(teammate - origin)
    distance = physics.norm(origin - teammate)
    return largest_open_angle(origin, angle - jnp.pi / 4, angle + jnp.pi / 4, opponents, distance)


def closest_distance(origin, others):
    """Distance from `origin` to the nearest of `others` (leading axis)."""
    return jnp.min(physics.norm(others - origin), axis=0)


def hfo_features(pos, body, ball_pos, stamina, last_action_ok):
    """The 24 high-level features of the agent (player 0), in HFO's order (`task.FEATURE_NAMES`)."""
    me, mate = pos[AGENT], pos[TEAMMATE]
    opponents = [pos[i] for i in OPPONENTS]
    opponent_pos = pos[jnp.array(OPPONENTS)]
    x = functools.partial(task.normalize, low=task.X_RANGE[0], high=task.X_RANGE[1])
    y = functools.partial(task.normalize, low=task.Y_RANGE[0], high=task.Y_RANGE[1])
    dist = functools.partial(task.normalize, low=0.0, high=task.MAX_DISTANCE)
    angle = functools.partial(task.normalize, low=-jnp.pi, high=jnp.pi)
    opening = functools.partial(task.normalize, low=0.0, high=jnp.pi)
    goal = jnp.array(task.GOAL_CENTRE)
    kickable = physics.norm(ball_pos - me) <= task.KICKABLE_AREA
    order = jnp.argsort(physics.norm(opponent_pos - me))
    nearest_first = opponent_pos[order]
    opponent_numbers = UNIFORM_NUMBERS[jnp.array(OPPONENTS)][order]
    return jnp.stack(
        [
            x(me[0]),
            y(me[1]),
            angle(body[AGENT]),
            x(ball_pos[0]),
            y(ball_pos[1]),
            jnp.where(kickable, task.FEAT_MAX, task.FEAT_MIN),
            dist(physics.norm(goal - me)),
            angle(physics.heading(goal - me)),
            opening(goal_opening_angle(me, opponents)),
            dist(closest_distance(me, opponent_pos)),
            opening(goal_opening_angle(mate, opponents)),
            dist(closest_distance(mate, opponent_pos)),
            opening(pass_opening_angle(me, mate, opponents)),
            x(mate[0]),
            y(mate[1]),
            UNIFORM_NUMBERS[TEAMMATE],
            x(nearest_first[0, 0]),
            y(nearest_first[0, 1]),
            opponent_numbers[0],
            x(nearest_first[1, 0]),
            y(nearest_first[1, 1]),
            opponent_numbers[1],
            jnp.where(last_action_ok, task.FEAT_MAX, task.FEAT_MIN),
            task.normalize(stamina[AGENT], 0.0, task.OBSERVED_STAMINA_MAX),
        ]
    )
