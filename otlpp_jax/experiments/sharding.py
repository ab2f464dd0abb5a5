"""The seed axis over devices: every per-seed array is split along its leading axis.

Seeds are independent, so splitting them over devices needs no communication and gives the
same numbers as one device. With `n` devices the mesh uses the largest count that divides the
number of seeds. Multi-host runs call `initialize()` first: it starts `jax.distributed` when
`JAX_COORDINATOR_ADDRESS` is set (with `JAX_NUM_PROCESSES` and `JAX_PROCESS_ID`), so
`jax.devices()` then lists every host's devices.
"""

import math
import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "seeds"


def initialize():
    """`jax.distributed.initialize()` from the environment, if a coordinator is set."""
    address = os.environ.get("JAX_COORDINATOR_ADDRESS")
    if address:
        jax.distributed.initialize(
            coordinator_address=address,
            num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
            process_id=int(os.environ["JAX_PROCESS_ID"]),
        )


def seed_sharding(num_seeds, devices=None):
    """A NamedSharding of the leading (seed) axis over the largest number of devices that
    divides `num_seeds` (a one-device mesh on one device, so every run commits its arrays
    the same way and each program compiles once)."""
    devices = jax.devices() if devices is None else devices
    count = math.gcd(num_seeds, len(devices))
    return NamedSharding(Mesh(np.asarray(devices[:count]), (AXIS,)), PartitionSpec(AXIS))


def shard(tree, sharding):
    """`tree` with every leaf split along its leading (seed) axis."""
    return jax.device_put(tree, sharding)


def replicate(tree, sharding):
    """`tree` copied whole onto every device of `sharding`'s mesh."""
    return jax.device_put(tree, NamedSharding(sharding.mesh, PartitionSpec()))
