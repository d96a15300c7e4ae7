"""Training the PE ensemble, as PETS's ``BNN.train`` does it.

Standardisation refitted on the training rows before every call, one bootstrap resample per
member drawn per call and reshuffled each epoch, minibatches of ``batch_size`` (final partial
batch masked), Adam on the summed member losses plus per-layer L2 decay and the bound penalty.
The data live in a fixed-capacity :class:`fitjax.core.buffer.Buffer` and the minibatch loop has
a traced trip count, so nothing recompiles as the buffer fills.  Every random draw over the rows
(holdout split, bootstrap, epoch shuffles) is made per row (``fold_in(key, row)``), so training
on the same rows gives the same result in a buffer of any capacity (up to float rounding in the
reductions): a run extended to more iterations (:mod:`fitjax.runs.restore`) continues as if
sized for them.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from fitjax.core.buffer import Buffer, per_row_randint, per_row_uniform
from fitjax.supervisor.network import (
    EnsembleNetwork,
    EnsembleState,
    masked_standardization,
)

__all__ = ["make_train"]


def _masked_permutation(key: jax.Array, valid: jax.Array) -> jax.Array:
    """Indices ``[..., N]``: a random order of the ``valid`` positions first, then the rest.

    Position ``n``'s sort key depends on ``(key, n)`` only (:func:`fitjax.core.buffer.per_row_uniform`)
    and the sort is stable, so the order of the valid positions does not depend on ``N``: a
    buffer grown to a larger capacity shuffles its rows exactly as before."""
    n = valid.shape[-1]
    u = jnp.moveaxis(per_row_uniform(key, n, valid.shape[:-1]), 0, -1)
    return jnp.argsort(jnp.where(valid, u, 2.0), axis=-1, stable=True)


def make_train(network: EnsembleNetwork) -> Callable[[EnsembleState, Buffer, jax.Array], tuple[EnsembleState, dict]]:
    """``train(state, buffer, key) -> (state, metrics)`` for ``network`` (not jitted)."""
    config = network.config
    num_e = network.num_members
    bs = config.batch_size
    optimizer = network.optimizer()

    def loss_fn(net, x, y, m):
        """Summed PETS member losses on a minibatch x [E,B,D], y [E,B,O], row mask m [B]."""
        mean, logvar = network.forward(net, x)
        per_row = jnp.mean(jnp.square(mean - y) * jnp.exp(-logvar) + logvar, axis=-1)  # [E,B]
        per_row = jnp.where(m[None, :], per_row, 0.0)
        member = jnp.sum(per_row, axis=-1) / jnp.maximum(jnp.sum(m.astype(jnp.float32)), 1.0)
        decay = sum(d * 0.5 * jnp.sum(jnp.square(layer["w"])) for d, layer in zip(config.weight_decays, net["layers"]))
        penalty = config.logvar_bound_penalty * (jnp.sum(net["max_logvar"]) - jnp.sum(net["min_logvar"]))
        return jnp.sum(member) + decay + penalty

    def masked_mse(net, x, y, mask):
        """Mean over members of the masked MSE of the mean prediction on x [N,D]."""
        mean, _ = network.forward(net, x)
        se = jnp.where(mask[None, :, None], jnp.square(mean - y[None]), 0.0)
        count = jnp.maximum(jnp.sum(mask.astype(jnp.float32)), 1.0)
        return jnp.mean(jnp.sum(se, axis=(1,)) / count)  # mean over members and dims

    def train(state: EnsembleState, buffer: Buffer, key: jax.Array):
        """Refit standardisation and train on all valid buffer rows: ``epochs`` epochs, or more
        while the data is small so that at least ``min_steps`` minibatch steps are taken."""
        obs = buffer.data["obs"]
        cap = obs.shape[0]
        n = jnp.clip(buffer.size, 0, cap).astype(jnp.int32)
        valid = jnp.arange(cap) < n
        inputs = network.features(obs, buffer.data["action"])
        targets = (buffer.data["next_obs"] - obs).astype(jnp.float32)
        # Invalid rows may hold anything; zero them so they cannot leak NaN into gradients.
        inputs = jnp.where(valid[:, None], inputs, 0.0)
        targets = jnp.where(valid[:, None], targets, 0.0)
        k_split, k_boot, k_epochs = jax.random.split(key, 3)

        # Train / holdout split (PETS: a random permutation, the first num_holdout held out).
        if config.holdout_fraction > 0:
            order = _masked_permutation(k_split, valid)
            n_hold = jnp.floor(n.astype(jnp.float32) * config.holdout_fraction).astype(jnp.int32)
        else:
            order = jnp.arange(cap)
            n_hold = jnp.zeros((), jnp.int32)
        n_train = n - n_hold
        pos = jnp.arange(cap)
        train_mask = jnp.zeros((cap,), bool).at[order].set((pos >= n_hold) & (pos < n))
        hold_mask = jnp.zeros((cap,), bool).at[order].set(pos < n_hold)

        mu, sigma = masked_standardization(inputs, train_mask)
        x_all = jnp.where(valid[:, None], (inputs - mu) / sigma, 0.0)

        # One bootstrap resample per member (columns [0, n_train) used), shuffled each epoch.
        # Column c's draws depend on (k_boot, c) only: the same for every buffer capacity.
        boot = n_hold + per_row_randint(k_boot, cap, (num_e,), 0, jnp.maximum(n_train, 1)).T
        rows = order[boot]  # [E, cap] row indices into the buffer
        cap_pad = -(-cap // bs) * bs
        num_batches = (n_train + bs - 1) // bs
        col_valid = jnp.broadcast_to(jnp.arange(cap) < n_train, (num_e, cap))
        num_epochs = jnp.maximum(config.epochs, -(-config.min_steps // jnp.maximum(num_batches, 1))).astype(jnp.int32)
        # The reported losses are those of the last ``epochs`` epochs.
        first_logged = num_epochs - config.epochs

        def epoch(e, carry):
            net, opt_state, losses = carry
            perm = _masked_permutation(jax.random.fold_in(k_epochs, e), col_valid)
            idx = jnp.take_along_axis(rows, perm, axis=1)
            idx = jnp.pad(idx, ((0, 0), (0, cap_pad - cap)))

            def step(b, inner):
                net, opt_state, total = inner
                start = b * bs
                bidx = jax.lax.dynamic_slice_in_dim(idx, start, bs, axis=1)  # [E, bs]
                bmask = start + jnp.arange(bs) < n_train
                loss, grads = jax.value_and_grad(loss_fn)(net, x_all[bidx], targets[bidx], bmask)
                updates, opt_state = optimizer.update(grads, opt_state, net)
                return optax.apply_updates(net, updates), opt_state, total + loss

            net, opt_state, total = jax.lax.fori_loop(
                0, num_batches, step, (net, opt_state, jnp.zeros((), jnp.float32))
            )
            mean_loss = total / jnp.maximum(num_batches, 1).astype(jnp.float32)
            slot = jnp.where(e >= first_logged, e - first_logged, config.epochs)
            return net, opt_state, losses.at[slot].set(mean_loss, mode="drop")

        net, opt_state, losses = jax.lax.fori_loop(
            0,
            num_epochs if config.min_steps else config.epochs,
            epoch,
            (state.params, state.opt_state, jnp.zeros((config.epochs,), jnp.float32)),
        )

        train_mse = masked_mse(net, x_all, targets, train_mask)
        finite = jnp.all(jnp.isfinite(losses)) & jnp.isfinite(train_mse)
        finite &= jnp.all(jnp.stack([jnp.all(jnp.isfinite(p)) for p in jax.tree.leaves(net)]))
        bad_rows = valid & ~(jnp.all(jnp.isfinite(inputs), axis=1) & jnp.all(jnp.isfinite(targets), axis=1))
        metrics = {
            "loss": losses[-1] if config.epochs else jnp.zeros((), jnp.float32),
            "epoch_losses": losses,
            "train_mse": train_mse,
            "nan": ~finite,
            "nonfinite_rows": jnp.sum(bad_rows.astype(jnp.int32)),
            "num_rows": n,
            "num_train": n_train,
            "num_steps": num_batches * num_epochs,
            "max_logvar_mean": jnp.mean(net["max_logvar"]),
            "min_logvar_mean": jnp.mean(net["min_logvar"]),
        }
        if config.holdout_fraction > 0:
            metrics["val_mse"] = masked_mse(net, x_all, targets, hold_mask)
            metrics["num_holdout"] = n_hold
        new_state = EnsembleState(
            params=net,
            opt_state=opt_state,
            input_mean=mu,
            input_std=sigma,
            train_calls=state.train_calls + 1,
        )
        return new_state, metrics

    return train
