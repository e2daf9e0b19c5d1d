"""The executor layer on a toy job (no flight): replicas, block placement, block order."""

import jax
import jax.numpy as jnp
import numpy as np

import rocket_jax as rj


class _Offset(rj.AbstractReplicatedJob):
    """Block b's output is b + offset: which replica ran a block shows in its output."""

    offset: jax.Array

    def realization_steps_per_block(self) -> int:
        return 1

    def block_outputs(self, block_id: int):
        return {"value": jnp.asarray(block_id, float) + self.offset}


def test_a_replicated_job_is_copied_to_every_device():
    device = jax.local_devices()[0]
    job = _Offset(jnp.asarray(0.5))
    replicas = job.prepare([device, device, device])
    assert len(replicas) == 3
    for replica in replicas:
        assert replica.offset.devices() == {device}
        assert float(replica.offset) == 0.5


def test_block_b_runs_on_replica_b_mod_the_device_count():
    replicas = [_Offset(jnp.asarray(0.0)), _Offset(jnp.asarray(100.0))]
    runs = {b: replicas[0].run_block(replicas, b) for b in range(5)}
    assert {b: float(out["value"]) for b, out in runs.items()} == {
        0: 0.0,
        1: 101.0,
        2: 2.0,
        3: 103.0,
        4: 4.0,
    }
    assert all(isinstance(out["value"], np.ndarray) for out in runs.values())


def test_local_devices_yield_blocks_in_the_order_asked():
    device = jax.local_devices()[0]
    order = [3, 0, 4, 1, 2]
    results = rj.LocalDevices((device, device)).results(_Offset(jnp.asarray(0.25)), order)
    assert [float(out["value"]) for out in results] == [b + 0.25 for b in order]
