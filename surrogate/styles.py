"""Teammate styles as data: one dataclass of floats, the five named styles points in it.

The styles differ where ad hoc teamwork needs them to: where the teammate goes (the team model
sees only its x, y) and what makes a good partner for it. `random_style` samples unseen
teammates from the same box.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from surrogate import fitted


@struct.dataclass
class TeammateStyle:
    """How the scripted teammate plays. Distances in metres, angles in radians."""

    shoot_range: float  # shoots when this close to the goal centre...
    shot_safety: float  # ...and defenders miss the shot's path by at least this many cycles
    pass_tendency: float  # chance per decision with the ball of passing to an open agent
    pass_opening: float  # smallest pass opening angle it passes through (beyond agent2d's check)
    pass_lead: float  # passes only when that leaves the ball this much more field value
    dribble_distance: float  # how far ahead it kicks the ball when dribbling
    dribble_angle: float  # how far its dribble line turns from the goal toward the wing
    dribble_safety: float  # metres of room from defenders beyond agent2d's dribble check
    # Where it waits (its formation): x = support_depth + support_follow * ball x;
    # y = support_offset + support_drift * ball x + support_spread * ball y, plus
    # support_width towards the side the ball is not on.
    support_depth: float
    support_follow: float
    support_offset: float
    support_drift: float
    support_spread: float
    support_width: float
    marking_response: float  # how far it moves away from the nearest defender when waiting
    intercept_margin: float  # leaves a loose ball to the agent unless this much nearer to it
    # ...or, while the agent is not going for the ball (`teammate.chases_ball`), this much: real
    # helios heads for a loose ball it is 0-5 m farther from than a NOOP agent in .57-.72 of
    # cycles, the surrogate's with one margin in .39; with an agent running for it the two
    # agree (.77/.69 at 0-2 m, .45/.51 at 2-5 m; 200 real episodes a policy, 2026-12-23).
    idle_margin: float
    run_power: float  # dash power while positioning (intercepts are always at full power)
    # ...and while the agent holds the ball within teammate.HOLD_RANGE: agent2d's
    # get_normal_dash_power gives stamina_inc_max x 1.1 = 49.5 there (1.7 x = 76.5 elsewhere).
    # Real base and helios then move 0.36-0.47 m a cycle, the surrogate's at run_power 0.59-0.70
    # (400 real episodes of scripted and of passer a teammate, 2026-12-23).
    hold_power: float
    # The farthest from the ball it kicks a self pass (agent2d's SelfPass, its "long dribble":
    # the ball kicked into space and run onto in 5-20 full dashes, up to about 20 m; 25 leaves
    # it every course, 0 none: `controllers.self_pass`).
    self_pass_distance: float = 0.0
    # ...and the farthest x it receives one at (agent2d's run stops 2.5 m short of the goal
    # line, 50; real helios's long kicks end short of x 45 in .99 of 771, real base's beyond
    # it in .20 of 432: 200-300 real episodes a policy, 2026-12-23).
    self_pass_end_x: float = 50.0


# Valid range of every field: the box `random_style` samples and `validate` checks.
STYLE_BOUNDS = {
    "shoot_range": (8.0, 32.0),
    "shot_safety": (-3.0, 3.0),
    "pass_tendency": (0.0, 1.0),
    "pass_opening": (0.0, 0.75),
    "pass_lead": (-10.0, 20.0),
    "dribble_distance": (1.0, 10.0),
    "dribble_angle": (0.0, 1.2),
    "dribble_safety": (-2.0, 5.0),
    "support_depth": (-15.0, 20.0),
    "support_follow": (0.0, 1.2),
    "support_offset": (-15.0, 15.0),
    "support_drift": (-0.8, 0.8),
    "support_spread": (0.0, 1.2),
    "support_width": (0.0, 25.0),
    "marking_response": (0.0, 8.0),
    "intercept_margin": (-5.0, 5.0),
    "idle_margin": (-8.0, 5.0),
    "run_power": (30.0, 100.0),
    "hold_power": (20.0, 100.0),
    "self_pass_distance": (0.0, 25.0),
    "self_pass_end_x": (30.0, 50.0),
}
FIELDS = tuple(f.name for f in dataclasses.fields(TeammateStyle))
assert set(FIELDS) == set(STYLE_BOUNDS)

# The styles as designed; `otlpp fit` moves agent2d's and helios' toward real HFO (STYLES).
DESIGNED_STYLES = {
    # Balanced agent2d: shoots from middle range, dribbles toward goal, supports at an angle;
    # like agent2d's action chain, it always passes when the pass is worth more.
    "agent2d": TeammateStyle(
        shoot_range=20.0,
        shot_safety=0.0,
        pass_tendency=1.0,
        pass_opening=0.0,
        pass_lead=5.0,
        dribble_distance=3.0,
        dribble_angle=0.0,
        dribble_safety=0.0,
        support_depth=6.0,
        support_follow=1.0,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=1.0,
        support_width=10.0,
        marking_response=2.0,
        intercept_margin=-3.0,
        idle_margin=-3.0,
        run_power=80.0,
        hold_power=49.5,
    ),
    # A finisher that feeds runs: waits 12 m ahead in the middle, leaves loose balls to the
    # agent unless it is 5 m nearer (but fetches one an idle agent is 4 m nearer), barely
    # dribbles, shoots from 26 m through any gap, and passes half the time, but only when
    # the spot ahead of the agent is worth 4 m more.
    "helios": TeammateStyle(
        shoot_range=26.0,
        shot_safety=-3.0,
        pass_tendency=0.5,
        pass_opening=0.1,
        pass_lead=4.0,
        dribble_distance=1.0,
        dribble_angle=0.1,
        dribble_safety=0.0,
        support_depth=12.0,
        support_follow=1.0,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=1.0,
        support_width=0.0,
        marking_response=5.0,
        intercept_margin=5.0,
        idle_margin=-4.0,
        run_power=100.0,
        hold_power=49.5,
    ),
    # A trailing shooter: supports from well behind the ball, gives it back often and shoots
    # through tight gaps from 21 m; the agent has to carry the ball forward.
    "aut": TeammateStyle(
        shoot_range=21.0,
        shot_safety=-2.5,
        pass_tendency=0.4,
        pass_opening=0.2,
        pass_lead=-8.0,
        dribble_distance=7.0,
        dribble_angle=0.4,
        dribble_safety=1.0,
        support_depth=-14.0,
        support_follow=1.0,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=1.0,
        support_width=3.0,
        marking_response=1.0,
        intercept_margin=-3.0,
        idle_margin=-3.0,
        run_power=80.0,
        hold_power=80.0,
    ),
    # A winger: waits behind the ball out on the far wing, leaves loose balls the agent reaches
    # sooner, never passes, runs the ball down the wing and shoots from 28 m.
    "gliders": TeammateStyle(
        shoot_range=28.0,
        shot_safety=-1.5,
        pass_tendency=0.0,
        pass_opening=0.3,
        pass_lead=-8.0,
        dribble_distance=2.0,
        dribble_angle=0.3,
        dribble_safety=1.5,
        support_depth=-12.0,  # well behind: with rcssserver collisions -4 played like agent2d
        support_follow=1.0,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=1.0,
        support_width=22.0,
        marking_response=2.0,
        intercept_margin=1.0,
        idle_margin=1.0,
        run_power=70.0,
        hold_power=70.0,
    ),
    # A runner into space: waits deep behind the defence, well away from its marker, and
    # gives the ball back a third of the time.
    "receptivity": TeammateStyle(
        shoot_range=24.0,
        shot_safety=-1.0,
        pass_tendency=0.3,
        pass_opening=0.2,
        pass_lead=-8.0,
        dribble_distance=5.0,
        dribble_angle=0.3,
        dribble_safety=1.5,
        support_depth=18.0,
        support_follow=1.0,
        support_offset=0.0,
        support_drift=0.0,
        support_spread=1.0,
        support_width=12.0,
        marking_response=7.0,
        intercept_margin=-1.0,
        idle_margin=-1.0,
        run_power=100.0,
        hold_power=100.0,
    ),
}


# The named styles: as designed, with the committed fit's values (`surrogate.fidelity`).
STYLES = {
    name: style.replace(**fitted.values().get(name, {})) for name, style in DESIGNED_STYLES.items()
}


def validate(style: TeammateStyle) -> TeammateStyle:
    """Check every field is a finite number inside STYLE_BOUNDS (eagerly; raises ValueError)."""
    if not isinstance(style, TeammateStyle):
        raise TypeError(f"expected a TeammateStyle, got {type(style).__name__}")
    for name in FIELDS:
        low, high = STYLE_BOUNDS[name]
        values = np.asarray(getattr(style, name), dtype=np.float64)
        if not np.all(np.isfinite(values)) or np.any(values < low) or np.any(values > high):
            raise ValueError(
                f"TeammateStyle.{name}={getattr(style, name)!r} is outside its valid range "
                f"[{low}, {high}]"
            )
    return style


def style_by_name(name: str) -> TeammateStyle:
    """A named style; unknown names raise a ValueError listing the valid ones."""
    if name not in STYLES:
        raise ValueError(f"unknown teammate style {name!r}; valid styles: {sorted(STYLES)}")
    return STYLES[name]


def random_style(key: jax.Array) -> TeammateStyle:
    """An unseen teammate: every field uniform in its STYLE_BOUNDS range (jittable)."""
    keys = jax.random.split(key, len(FIELDS))
    return TeammateStyle(
        **{
            name: jax.random.uniform(k, minval=STYLE_BOUNDS[name][0], maxval=STYLE_BOUNDS[name][1])
            for name, k in zip(FIELDS, keys, strict=True)
        }
    )


def stack(styles) -> TeammateStyle:
    """Stack styles on a leading axis, so one vmapped batch of envs can mix teammates."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *styles)
