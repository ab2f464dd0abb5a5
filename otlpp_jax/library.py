"""The library of prior teammates (paper, Fig. 1 `LearnAboutPriorTeammate` output): policies and
team models, stacked on a leading entry axis, saved and loaded with orbax.

A checkpoint holds the arrays (`state`, StandardSave) and a JSON `meta` with the teammate names,
the DQN config, the task's feature indices and a format version; loading checks all of them.
"""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import struct

from otlpp_jax import dqn, task, team_model

FORMAT_VERSION = 1


@struct.dataclass
class Library:
    """Policies (DQN params) and team models of prior teammates, entry i for `names[i]`."""

    params: tuple
    team_models: team_model.TeamModel
    names: tuple = struct.field(pytree_node=False)

    def __len__(self):
        return len(self.names)

    def policy(self, index):
        """The params of entry `index` (works with a traced index inside jit)."""
        return jax.tree.map(lambda x: x[index], self.params)


def make(params, team_models, names):
    """A library from per-teammate params and (unstacked) team models, in the same order."""
    params, team_models, names = list(params), list(team_models), tuple(names)
    if not names or not len(params) == len(team_models) == len(names):
        raise ValueError(
            f"need the same positive number of params, team models and names; got "
            f"{len(params)}, {len(team_models)}, {len(names)}"
        )
    return Library(
        params=jax.tree.map(lambda *xs: jnp.stack(xs), *params),
        team_models=team_model.stack(team_models),
        names=names,
    )


def _meta(library, config):
    return {
        "format_version": FORMAT_VERSION,
        "names": list(library.names),
        "config": dataclasses.asdict(config),
        "selected_features": list(task.SELECTED_FEATURES),
        "teammate_xy_in_state": list(task.TEAMMATE_XY_IN_STATE),
        "num_transitions": int(library.team_models.next_states.shape[1]),
    }


def _check_matches(library, config):
    for i, layer in enumerate(library.params):
        expected = (config.layer_sizes[i], config.layer_sizes[i + 1])
        if layer["kernel"].shape[1:] != expected:
            raise ValueError(
                f"library layer {i} has kernel shape {layer['kernel'].shape[1:]} but the config "
                f"expects {expected} (layer sizes {config.layer_sizes})"
            )
    if len(library.params) != config.num_layers:
        raise ValueError(f"library has {len(library.params)} layers, config {config.num_layers}")
    features = library.team_models.next_states.shape[-1]
    if features != config.num_features:
        raise ValueError(
            f"team models have {features} features but config.num_features={config.num_features}"
        )


def save(directory, library, config, step=0):
    """Write `library` (with `config`) as checkpoint `step` under `directory`."""
    _check_matches(library, config)
    state = {"params": library.params, "team_models": library.team_models}
    with ocp.CheckpointManager(pathlib.Path(directory).absolute()) as manager:
        manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(state),
                meta=ocp.args.JsonSave(_meta(library, config)),
            ),
        )
        manager.wait_until_finished()


def _config_from_meta(meta):
    fields = dict(meta["config"])
    fields["hidden_sizes"] = tuple(fields["hidden_sizes"])
    return dqn.DQNConfig(**fields)


def _restore(manager, step, path, **items):
    try:
        return manager.restore(step, args=ocp.args.Composite(**items))
    except Exception as error:
        raise ValueError(
            f"damaged or unreadable library checkpoint at {path} (step {step}): {error}"
        ) from error


def load(directory, config=None, step=None):
    """(library, config) from `directory` (latest step by default).

    Raises ValueError when the checkpoint is missing or damaged, its format version or feature
    indices differ from this code's, or its dimensions differ from `config` (if given).
    """
    path = pathlib.Path(directory).absolute()
    if not path.is_dir():
        raise ValueError(f"no library checkpoint directory at {path}")
    with ocp.CheckpointManager(path) as manager:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise ValueError(f"no library checkpoint under {path}")
        meta = _restore(manager, step, path, meta=ocp.args.JsonRestore())["meta"]
        saved_config = _check_meta(meta, config, path)
        abstract = _abstract_state(meta, saved_config)
        restored = _restore(manager, step, path, state=ocp.args.StandardRestore(abstract))["state"]
    library = Library(
        params=tuple(restored["params"]),
        team_models=restored["team_models"],
        names=tuple(meta["names"]),
    )
    _check_matches(library, saved_config)
    return library, saved_config


def _check_meta(meta, config, path):
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(
            f"library at {path} has format version {version}; this code reads {FORMAT_VERSION}"
        )
    if tuple(meta["selected_features"]) != task.SELECTED_FEATURES or tuple(
        meta["teammate_xy_in_state"]
    ) != (task.TEAMMATE_XY_IN_STATE):
        raise ValueError(
            f"library at {path} uses features {meta['selected_features']} (teammate x, y at "
            f"{meta['teammate_xy_in_state']}); this task uses {list(task.SELECTED_FEATURES)} "
            f"(at {list(task.TEAMMATE_XY_IN_STATE)})"
        )
    saved = _config_from_meta(meta)
    if config is not None:
        for name in ("num_features", "num_actions", "hidden_sizes"):
            if getattr(saved, name) != getattr(config, name):
                raise ValueError(
                    f"library at {path} has {name}={getattr(saved, name)} but the config has "
                    f"{name}={getattr(config, name)}"
                )
    return saved


def _abstract_state(meta, config):
    entries, rows, features = len(meta["names"]), meta["num_transitions"], config.num_features

    def spec(shape, dtype=np.float32):
        return jax.ShapeDtypeStruct(shape, dtype)

    sizes = config.layer_sizes
    params = tuple(
        {"kernel": spec((entries, a, b)), "bias": spec((entries, b))}
        for a, b in zip(sizes[:-1], sizes[1:], strict=True)
    )
    models = team_model.TeamModel(
        states_t=spec((entries, features, rows)),
        next_states=spec((entries, rows, features)),
        sq_norms=spec((entries, rows)),
        valid=spec((entries, rows), np.bool_),
    )
    return {"params": params, "team_models": models}
