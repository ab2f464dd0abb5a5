"""Parameter sharing between DQNs (paper, Fig. 2 `TransferKnowledge` and "Parameter Sharing").

Params are a tuple of layers ordered from the input (the layout of `otlpp_jax.dqn`), each a
dict of arrays. Transfer copies the first k layers of the source into a new network; freezing
keeps the first k layers bit-identical during later learning via an optax label mask.
"""

import jax
import optax

TRAINABLE = "trainable"
FROZEN = "frozen"


def _check_layers(params, what):
    if not isinstance(params, tuple | list) or not params:
        raise ValueError(
            f"{what} must be a non-empty tuple of layers (from the input); got {params!r}"
        )


def _check_num_layers(num_layers, total, what="num_layers"):
    if isinstance(num_layers, bool) or not isinstance(num_layers, int):
        raise ValueError(f"{what} must be an int in [1, {total}]; got {num_layers!r}")
    if not 1 <= num_layers <= total:
        raise ValueError(f"{what}={num_layers} is outside [1, {total}] for a {total}-layer network")


def transfer_knowledge(source_params, target_params, num_layers=None):
    """Target params with the first `num_layers` layers (all by default) taken from the source.

    The paper transfers all layers (same task, new teammate); transferring only the shallower
    layers is its suggested alternative for larger changes. Shapes must match layer by layer.
    """
    _check_layers(source_params, "source_params")
    _check_layers(target_params, "target_params")
    if len(source_params) != len(target_params):
        raise ValueError(
            f"source has {len(source_params)} layers but target has {len(target_params)}"
        )
    total = len(target_params)
    num_layers = total if num_layers is None else num_layers
    _check_num_layers(num_layers, total)
    for i, (src, tgt) in enumerate(zip(source_params, target_params, strict=True)):
        src_shapes = jax.tree.map(lambda x: x.shape, src)
        tgt_shapes = jax.tree.map(lambda x: x.shape, tgt)
        if src_shapes != tgt_shapes:
            raise ValueError(f"layer {i} shapes differ: source {src_shapes}, target {tgt_shapes}")
    return tuple(source_params[:num_layers]) + tuple(target_params[num_layers:])


def freeze_mask(params, num_frozen):
    """A pytree of bools like `params`: True for the leaves of the first `num_frozen` layers."""
    _check_layers(params, "params")
    if num_frozen != 0:
        _check_num_layers(num_frozen, len(params), "num_frozen")
    return tuple(
        jax.tree.map(lambda _, frozen=i < num_frozen: frozen, layer)
        for i, layer in enumerate(params)
    )


def freeze(tx, num_frozen):
    """`tx` for the trainable layers, zero updates for the first `num_frozen` layers.

    Frozen leaves get an update of exactly 0 and no optimiser state, so they stay bit-identical.
    """
    if num_frozen == 0:
        return tx

    def labels(params):
        mask = freeze_mask(params, num_frozen)
        return jax.tree.map(lambda frozen: FROZEN if frozen else TRAINABLE, mask)

    return optax.multi_transform({TRAINABLE: tx, FROZEN: optax.set_to_zero()}, labels)
