"""Saving and loading a DQN train state with orbax, and the checkpoint helpers `library` shares.

A checkpoint is one step of an `ocp.CheckpointManager` directory: the arrays (`state`,
StandardSave) and a JSON `meta` with a format version, the DQN config, the task's feature
indices, the step, the leading (seed) batch shape and the caller's `extra` meta. Loading checks
the meta first, then restores into the abstract train state of the config (`jax.eval_shape` of
`dqn.init`, so nothing is computed). Every failure is a ValueError naming the path; nothing
existing is overwritten unless asked.
"""

import dataclasses
import json
import pathlib

import jax
import orbax.checkpoint as ocp

from otlpp_jax import dqn, task

FORMAT_VERSION = 1
CONFIG_DIMENSIONS = ("num_features", "num_actions", "hidden_sizes")
# frozen_layers shapes the optimiser state (optax.multi_transform), so it must match too.
TRAIN_STATE_FIELDS = (*CONFIG_DIMENSIONS, "frozen_layers")
_WHAT = "train state"


def save(directory, train_state, config, step, extra_meta=None, overwrite=False):
    """Write `train_state` (a `dqn.TrainState` of `config`, optionally stacked on leading seed
    axes) as checkpoint `step` under `directory`, with JSON-serialisable `extra_meta`.

    Raises ValueError when the state does not match `config`, `extra_meta` is not JSON, or
    step `step` exists already and `overwrite` is False.
    """
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise ValueError(f"checkpoint step must be a non-negative int, got {step!r}")
    batch_shape = _check_state(train_state, config)
    meta = {
        **task_meta(config, FORMAT_VERSION),
        "step": step,
        "batch_shape": list(batch_shape),
        "extra": {} if extra_meta is None else extra_meta,
    }
    try:
        json.dumps(meta)
    except (TypeError, ValueError) as error:
        raise ValueError(f"extra_meta is not JSON-serialisable: {error}") from error
    write(directory, step, train_state, meta, what=_WHAT, overwrite=overwrite)


def load(directory, config, step=None):
    """(train state, meta) of checkpoint `step` (the latest by default) under `directory`.

    Raises ValueError when the directory or step is missing, the checkpoint is damaged, its
    format version or feature indices differ from this code's, or its dimensions differ from
    `config`'s.
    """

    def abstract(meta, path):
        check_meta(
            meta, config, path, what=_WHAT, version=FORMAT_VERSION, fields=TRAIN_STATE_FIELDS
        )
        return abstract_train_state(config, tuple(meta["batch_shape"]))

    return read(directory, step, what=_WHAT, abstract=abstract)


def abstract_train_state(config, batch_shape=()):
    """The ShapeDtypeStruct tree of `dqn.init(..., config)`, with `batch_shape` leading axes."""
    state = jax.eval_shape(lambda: dqn.init(jax.random.key(0), config))
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct((*batch_shape, *x.shape), x.dtype), state)


def _check_state(train_state, config):
    """The leading batch shape of `train_state`, checked leaf by leaf against `config`."""
    if not isinstance(train_state, dqn.TrainState):
        raise ValueError(f"expected a dqn.TrainState, got {type(train_state).__name__}")
    batch_shape = tuple(jax.numpy.shape(train_state.update_step))
    expected = abstract_train_state(config, batch_shape)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(train_state)
    expected_leaves, expected_treedef = jax.tree_util.tree_flatten_with_path(expected)
    if treedef != expected_treedef:
        raise ValueError(
            f"train state structure does not match the config (layer sizes {config.layer_sizes}, "
            f"frozen_layers={config.frozen_layers})"
        )
    for (key_path, leaf), (_, spec) in zip(leaves, expected_leaves, strict=True):
        shape, dtype = jax.numpy.shape(leaf), jax.numpy.result_type(leaf)
        if shape != spec.shape or dtype != spec.dtype:
            raise ValueError(
                f"train state leaf {jax.tree_util.keystr(key_path)} is {dtype}{list(shape)} but "
                f"the config (layer sizes {config.layer_sizes}, batch shape {batch_shape}) "
                f"expects {spec.dtype}{list(spec.shape)}"
            )
    return batch_shape


# Helpers shared with `library`: `what` names the kind of checkpoint in every message.


def task_meta(config, version):
    """The meta every checkpoint carries: format version, DQN config, task feature indices."""
    return {
        "format_version": version,
        "config": dataclasses.asdict(config),
        "selected_features": list(task.SELECTED_FEATURES),
        "teammate_xy_in_state": list(task.TEAMMATE_XY_IN_STATE),
    }


def write(directory, step, state, meta, *, what, overwrite=False, max_to_keep=None):
    """Save `state` (StandardSave) and `meta` (JsonSave) as step `step` under `directory`.

    An existing step raises ValueError unless `overwrite`, which replaces it; with
    `max_to_keep`, older steps beyond that many are deleted after the save.
    """
    path = pathlib.Path(directory).absolute()
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep)
    with ocp.CheckpointManager(path, options=options) as manager:
        if step in manager.all_steps():
            if not overwrite:
                raise ValueError(
                    f"{what} checkpoint {step} already exists under {path} "
                    "(pass overwrite=True to replace it)"
                )
            manager.delete(step)
        # force: orbax otherwise skips (silently) any step not after the latest one.
        manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)
            ),
            force=True,
        )
        manager.wait_until_finished()


def read(directory, step, *, what, abstract):
    """(state, meta) of step `step` (latest if None) under `directory`.

    `abstract(meta, path)` checks the meta (raising ValueError) and returns the abstract state
    to restore into; a meta it cannot read (missing keys, wrong types) counts as damage.
    """
    path = pathlib.Path(directory).absolute()
    if not path.is_dir():
        raise ValueError(f"no {what} checkpoint directory at {path}")
    with ocp.CheckpointManager(path) as manager:
        steps = sorted(manager.all_steps())
        if not steps:
            raise ValueError(f"no {what} checkpoint under {path}")
        step = steps[-1] if step is None else step
        if step not in steps:
            raise ValueError(f"no {what} checkpoint {step} under {path} (steps {steps})")
        meta = restore(manager, step, path, what, meta=ocp.args.JsonRestore())["meta"]
        try:
            target = abstract(meta, path)
        except (KeyError, TypeError, AttributeError) as error:
            raise ValueError(
                f"damaged or unreadable {what} checkpoint at {path} (step {step}): bad meta "
                f"({type(error).__name__}: {error})"
            ) from error
        state = restore(manager, step, path, what, state=ocp.args.StandardRestore(target))
    return state["state"], meta


def restore(manager, step, path, what, **items):
    """`manager.restore` of the Composite `items`; any orbax failure as a ValueError."""
    try:
        return manager.restore(step, args=ocp.args.Composite(**items))
    except Exception as error:
        raise ValueError(
            f"damaged or unreadable {what} checkpoint at {path} (step {step}): {error}"
        ) from error


def config_from_meta(meta):
    """The DQNConfig saved in `meta` (JSON turns its tuple into a list)."""
    fields = dict(meta["config"])
    fields["hidden_sizes"] = tuple(fields["hidden_sizes"])
    return dqn.DQNConfig(**fields)


def check_meta(meta, config, path, *, what, version, fields=CONFIG_DIMENSIONS):
    """The saved config, after checking the format version, the task's feature indices and
    (if `config` is given) that `fields` of the saved config equal `config`'s."""
    saved_version = meta.get("format_version")
    if saved_version != version:
        raise ValueError(
            f"{what} at {path} has format version {saved_version}; this code reads {version}"
        )
    if tuple(meta["selected_features"]) != task.SELECTED_FEATURES or tuple(
        meta["teammate_xy_in_state"]
    ) != (task.TEAMMATE_XY_IN_STATE):
        raise ValueError(
            f"{what} at {path} uses features {meta['selected_features']} (teammate x, y at "
            f"{meta['teammate_xy_in_state']}); this task uses {list(task.SELECTED_FEATURES)} "
            f"(at {list(task.TEAMMATE_XY_IN_STATE)})"
        )
    saved = config_from_meta(meta)
    if config is not None:
        for name in fields:
            if getattr(saved, name) != getattr(config, name):
                raise ValueError(
                    f"{what} at {path} has {name}={getattr(saved, name)} but the config has "
                    f"{name}={getattr(config, name)}"
                )
    return saved
