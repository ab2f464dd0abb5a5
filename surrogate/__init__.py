"""A jittable 2v2 half-field soccer surrogate of HFO (gymnax-style functional API)."""

from surrogate.env import EnvParams, EnvState, HalfField2v2, make
from surrogate.styles import STYLE_BOUNDS, STYLES, TeammateStyle, random_style

__all__ = [
    "STYLES",
    "STYLE_BOUNDS",
    "EnvParams",
    "EnvState",
    "HalfField2v2",
    "TeammateStyle",
    "make",
    "random_style",
]
