"""The library of prior teammates (paper, Fig. 1 `LearnAboutPriorTeammate` output): policies and
team models, stacked on a leading entry axis, saved and loaded with orbax.

A checkpoint holds the arrays (`state`, StandardSave) and a JSON `meta` with the teammate names,
the DQN config, the task's feature indices and a format version; loading checks all of them.
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from otlpp_jax import checkpoint, team_model

FORMAT_VERSION = 1
_WHAT = "library"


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


def select(library, names):
    """The entries of `library` named `names`, in that order (e.g. leave-one-out libraries)."""
    missing = [name for name in names if name not in library.names]
    if missing or not names:
        raise ValueError(f"cannot select {list(names)}: the library holds {list(library.names)}")
    index = jnp.asarray([library.names.index(name) for name in names])
    return jax.tree.map(lambda x: x[index], library).replace(names=tuple(names))


def _meta(library, config):
    return {
        **checkpoint.task_meta(config, FORMAT_VERSION),
        "names": list(library.names),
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
    """Write `library` (with `config`) as checkpoint `step` under `directory` (a new step)."""
    _check_matches(library, config)
    state = {"params": library.params, "team_models": library.team_models}
    checkpoint.write(directory, step, state, _meta(library, config), what=_WHAT)


def load(directory, config=None, step=None):
    """(library, config) from `directory` (latest step by default).

    Raises ValueError when the checkpoint is missing or damaged, its format version or feature
    indices differ from this code's, or its dimensions differ from `config` (if given).
    """
    saved_config = None

    def abstract(meta, path):
        nonlocal saved_config
        saved_config = checkpoint.check_meta(meta, config, path, what=_WHAT, version=FORMAT_VERSION)
        return _abstract_state(meta, saved_config)

    restored, meta = checkpoint.read(directory, step, what=_WHAT, abstract=abstract)
    library = Library(
        params=tuple(restored["params"]),
        team_models=restored["team_models"],
        names=tuple(meta["names"]),
    )
    _check_matches(library, saved_config)
    return library, saved_config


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
