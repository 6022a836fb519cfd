# mypy: disable-error-code="no-untyped-def"
# (Numba types each kernel from the arrays of its first call, per dtype and layout; annotations
# would only restate "ndarray" on every argument.)
"""The ``compiled`` numerics' kernels: the policy network's epoch (forward pass, eq. 1's
gradient, backward pass and Adam's update) as Numba-compiled functions.

Imported only through ``app.core.compiled_network.kernels()``, which sets Numba's cache
directory first and turns a missing Numba into one clear error; nothing else imports this module.

The layout is ``app.core.lean_network``'s: a feature map is ``(channels, cells * batch)`` with
column ``cell * batch + b``; a convolution's windows ``(in_channels * 9, out_cells * batch)``
are gathered from the map below with ``window_index`` (an index equal to the map's cell count is
the zero padding), so the products are ``weight (out, in * 9) @ windows``. On the 7x9 board the
paddings shrink the last map to 2x2; on other boards (the adaptive-pool variant: padding 1
everywhere) the last map is max-pooled to 2x2. The products stay
BLAS calls (``np.dot``); everything between them (gathers, scatters, bias, ReLU, the loss's
gradient, Adam) is a compiled loop, so an epoch is one call with no Python between its steps.

Arithmetic is IEEE (no fastmath): the same inputs give the same bits on the same machine.
"""

from __future__ import annotations

import numba
import numpy as np

# Rows of the ``layout`` array: (offset, rows, columns) of each parameter in the flat buffer, in
# ``PolicyNetwork.parameters()`` order.
CONV1_W, CONV1_B, CONV2_W, CONV2_B, CONV3_W, CONV3_B, CONV4_W, CONV4_B = range(8)
HIDDEN_W, HIDDEN_B, OUT_W, OUT_B, LOCAL_IN_W, LOCAL_IN_B, LOCAL_OUT_W, LOCAL_OUT_B = range(8, 16)
TAPS = 9


@numba.njit(cache=True)
def _matrix(flat, layout, k):
    start, rows, columns = layout[k, 0], layout[k, 1], layout[k, 2]
    return flat[start : start + rows * columns].reshape(rows, columns)


@numba.njit(cache=True)
def _vector(flat, layout, k):
    start = layout[k, 0]
    return flat[start : start + layout[k, 1]]


@numba.njit(cache=True)
def _affine_relu(weight, bias, inputs):
    """relu(weight @ inputs + bias[:, None]), a new array."""
    out = np.dot(weight, inputs)
    for i in range(out.shape[0]):
        b = bias[i]
        for j in range(out.shape[1]):
            value = out[i, j] + b
            out[i, j] = value if value > 0 else 0
    return out


@numba.njit(cache=True)
def _gather(source, index, batch):
    """A convolution's windows ``(channels * 9, out_cells * batch)`` from the map ``source``."""
    channels, in_cells = source.shape[0], source.shape[1] // batch
    out_cells = index.shape[0] // TAPS
    windows = np.empty((channels * TAPS, out_cells * batch), source.dtype)
    for c in range(channels):
        for t in range(TAPS):
            row = c * TAPS + t
            for o in range(out_cells):
                cell, column = index[t * out_cells + o], o * batch
                if cell == in_cells:
                    for b in range(batch):
                        windows[row, column + b] = 0
                else:
                    start = cell * batch
                    for b in range(batch):
                        windows[row, column + b] = source[c, start + b]
    return windows


@numba.njit(cache=True)
def _scatter(windows_grad, index, in_cells, batch):
    """The gradient of the map a gather read, from the gradient of its windows (the gather's adjoint)."""
    channels = windows_grad.shape[0] // TAPS
    out_cells = index.shape[0] // TAPS
    map_grad = np.zeros((channels, in_cells * batch), windows_grad.dtype)
    for c in range(channels):
        for t in range(TAPS):
            row = c * TAPS + t
            for o in range(out_cells):
                cell, column = index[t * out_cells + o], o * batch
                if cell != in_cells:
                    start = cell * batch
                    for b in range(batch):
                        map_grad[c, start + b] += windows_grad[row, column + b]
    return map_grad


@numba.njit(cache=True)
def _max_pool(maps, height, width, batch):
    """Adaptive max-pool of ``(channels, height * width * batch)`` maps to 2x2 cells: features
    ``(channels * 4, batch)`` in torch's flatten order, and the cell each maximum came from
    (the first in scan order on ties, as torch's kernel takes it)."""
    channels = maps.shape[0]
    features = np.empty((channels * 4, batch), maps.dtype)
    winners = np.empty((channels * 4, batch), np.int64)
    for c in range(channels):
        for i in range(2):
            top, bottom = (i * height) // 2, -((-(i + 1) * height) // 2)
            for j in range(2):
                left, right = (j * width) // 2, -((-(j + 1) * width) // 2)
                row = c * 4 + i * 2 + j
                for b in range(batch):
                    best, winner = -np.inf, top * width + left
                    for r in range(top, bottom):
                        for col in range(left, right):
                            value = maps[c, (r * width + col) * batch + b]
                            if value > best or np.isnan(value):
                                best, winner = value, r * width + col
                    features[row, b], winners[row, b] = best, winner
    return features, winners


@numba.njit(cache=True)
def _unpool(features_grad, winners, channels, cells, batch):
    """The pooled maps' gradient: each feature's gradient to the cell its maximum came from."""
    maps_grad = np.zeros((channels, cells * batch), features_grad.dtype)
    for row in range(features_grad.shape[0]):
        c = row // 4
        for b in range(batch):
            maps_grad[c, winners[row, b] * batch + b] += features_grad[row, b]
    return maps_grad


@numba.njit(cache=True)
def _forward(params, layout, first_input, local, index2, index3, index4, pool):
    """Every activation the backward pass needs, and the logits ``(batch, 4)``. ``pool`` is
    empty on the 7x9 board (its paddings shrink the maps to 2x2) and (height, width) of the
    maps to max-pool on other boards (the adaptive-pool variant)."""
    batch = local.shape[0]
    a1 = _affine_relu(_matrix(params, layout, CONV1_W), _vector(params, layout, CONV1_B), first_input)
    x2 = _gather(a1, index2, batch)
    a2 = _affine_relu(_matrix(params, layout, CONV2_W), _vector(params, layout, CONV2_B), x2)
    x3 = _gather(a2, index3, batch)
    a3 = _affine_relu(_matrix(params, layout, CONV3_W), _vector(params, layout, CONV3_B), x3)
    x4 = _gather(a3, index4, batch)
    a4 = _affine_relu(_matrix(params, layout, CONV4_W), _vector(params, layout, CONV4_B), x4)
    if pool.shape[0] == 0:
        features = a4.reshape(a4.shape[0] * (a4.shape[1] // batch), batch)  # rows in torch's (C, H, W) order
        winners = np.empty((0, 0), np.int64)
    else:
        features, winners = _max_pool(a4, pool[0], pool[1], batch)
    hidden = _affine_relu(_matrix(params, layout, HIDDEN_W), _vector(params, layout, HIDDEN_B), features)
    global_logits = np.dot(_matrix(params, layout, OUT_W), hidden)  # (4, batch)
    local_hidden = np.dot(local, _matrix(params, layout, LOCAL_IN_W).T)  # (batch, 64)
    local_in_bias = _vector(params, layout, LOCAL_IN_B)
    for b in range(batch):
        for j in range(local_hidden.shape[1]):
            local_hidden[b, j] += local_in_bias[j]
    logits = np.dot(local_hidden, _matrix(params, layout, LOCAL_OUT_W).T)  # (batch, 4)
    out_bias, local_out_bias = _vector(params, layout, OUT_B), _vector(params, layout, LOCAL_OUT_B)
    for b in range(batch):
        for a in range(logits.shape[1]):
            logits[b, a] = (logits[b, a] + local_out_bias[a] + global_logits[a, b] + out_bias[a]) * 0.5
    return logits, (a1, x2, a2, x3, a3, x4, a4, features, hidden, local_hidden), winners


@numba.njit(cache=True)
def logits(params, layout, first_input, local, index2, index3, index4, pool):
    """The network's logits ``(batch, 4)``: ``PolicyNetwork.forward``."""
    return _forward(params, layout, first_input, local, index2, index3, index4, pool)[0]


@numba.njit(cache=True)
def _half_logit_gradient(logits, flat_pairs, mu):
    """Half of d (eq. 1 loss) / d logits (each branch counts 1/2), as
    ``preference_logit_gradient_array``: softmax, the pair terms added up, then the softmax's
    Jacobian; worked in float64 throughout and rounded to the logits' dtype once."""
    states, actions = logits.shape
    probabilities = np.empty((states, actions))
    for s in range(states):
        top = logits[s, 0]
        for a in range(1, actions):
            top = max(top, logits[s, a])
        total = 0.0
        for a in range(actions):
            probabilities[s, a] = np.exp(np.float64(logits[s, a]) - top)
            total += probabilities[s, a]
        for a in range(actions):
            probabilities[s, a] /= total
    flat = probabilities.reshape(-1)
    entries = mu.shape[0]
    summed = np.zeros(states * actions)
    for e in range(entries):
        i, j = flat_pairs[2 * e], flat_pairs[2 * e + 1]
        p1, p2 = flat[i] + 1e-7, flat[j] + 1e-7  # PROBABILITY_EPSILON
        scale = (p1 / (p1 + p2) - mu[e]) / entries
        summed[i] += scale / p1
        summed[j] -= scale / p2
    grad = np.empty(logits.shape, logits.dtype)
    for s in range(states):
        dot = 0.0
        for a in range(actions):
            dot += summed[s * actions + a] * probabilities[s, a]
        for a in range(actions):
            grad[s, a] = (summed[s * actions + a] - dot) * probabilities[s, a] * 0.5
    return grad


@numba.njit(cache=True)
def _store_row_sums(grads, layout, k, values):
    """The bias gradient ``values.sum(axis=1)`` into its place in the flat gradient buffer."""
    out = _vector(grads, layout, k)
    for i in range(values.shape[0]):
        total = values[i, 0]
        for j in range(1, values.shape[1]):
            total += values[i, j]
        out[i] = total


@numba.njit(cache=True)
def _relu_gradient(grad, activation):
    """``grad`` where the ReLU's output was positive, else zero, in place."""
    for i in range(grad.shape[0]):
        for j in range(grad.shape[1]):
            if not activation[i, j] > 0:
                grad[i, j] = 0


@numba.njit(cache=True)
def gradients(params, grads, layout, first_input, local, index2, index3, index4, pool, flat_pairs, mu):
    """Write every parameter's gradient of eq. 1's loss into ``grads`` (the flat gradient buffer)."""
    batch = local.shape[0]
    logits, activations, winners = _forward(params, layout, first_input, local, index2, index3, index4, pool)
    a1, x2, a2, x3, a3, x4, a4, features, hidden, local_hidden = activations
    half = _half_logit_gradient(logits, flat_pairs, mu)
    # the local branch
    _matrix(grads, layout, LOCAL_OUT_W)[:, :] = np.dot(half.T, local_hidden)
    _store_row_sums(grads, layout, LOCAL_OUT_B, half.T)
    local_hidden_grad = np.dot(half, _matrix(params, layout, LOCAL_OUT_W))  # (batch, 64)
    _matrix(grads, layout, LOCAL_IN_W)[:, :] = np.dot(local_hidden_grad.T, local)
    _store_row_sums(grads, layout, LOCAL_IN_B, local_hidden_grad.T)
    # the global branch's linear layers
    global_grad = np.ascontiguousarray(half.T)  # (4, batch)
    _matrix(grads, layout, OUT_W)[:, :] = np.dot(global_grad, hidden.T)
    _store_row_sums(grads, layout, OUT_B, global_grad)
    hidden_grad = np.dot(_matrix(params, layout, OUT_W).T, global_grad)  # (64, batch)
    _relu_gradient(hidden_grad, hidden)
    _matrix(grads, layout, HIDDEN_W)[:, :] = np.dot(hidden_grad, features.T)
    _store_row_sums(grads, layout, HIDDEN_B, hidden_grad)
    features_grad = np.dot(_matrix(params, layout, HIDDEN_W).T, hidden_grad)  # (256, batch)
    # the convolutions, top down
    if pool.shape[0] == 0:
        pre = features_grad.reshape(a4.shape)
    else:
        pre = _unpool(features_grad, winners, a4.shape[0], a4.shape[1] // batch, batch)
    _relu_gradient(pre, a4)
    _matrix(grads, layout, CONV4_W)[:, :] = np.dot(pre, x4.T)
    _store_row_sums(grads, layout, CONV4_B, pre)
    pre = _scatter(np.dot(_matrix(params, layout, CONV4_W).T, pre), index4, a3.shape[1] // batch, batch)
    _relu_gradient(pre, a3)
    _matrix(grads, layout, CONV3_W)[:, :] = np.dot(pre, x3.T)
    _store_row_sums(grads, layout, CONV3_B, pre)
    pre = _scatter(np.dot(_matrix(params, layout, CONV3_W).T, pre), index3, a2.shape[1] // batch, batch)
    _relu_gradient(pre, a2)
    _matrix(grads, layout, CONV2_W)[:, :] = np.dot(pre, x2.T)
    _store_row_sums(grads, layout, CONV2_B, pre)
    pre = _scatter(np.dot(_matrix(params, layout, CONV2_W).T, pre), index2, a1.shape[1] // batch, batch)
    _relu_gradient(pre, a1)
    _matrix(grads, layout, CONV1_W)[:, :] = np.dot(pre, first_input.T)
    _store_row_sums(grads, layout, CONV1_B, pre)


@numba.njit(cache=True)
def adam(params, grads, exp_avg, exp_avg_sq, step, lr):
    """``torch.optim.Adam(fused=True)``'s update (betas 0.9/0.999, eps 1e-8) over the flat
    buffers, in their dtype; ``step`` (one element, the parameters' dtype) counts the steps."""
    step[0] += 1
    t = np.float64(step[0])
    # the per-element constants in the parameters' dtype, as torch's kernel computes them
    constants = np.empty(5, params.dtype)
    constants[0] = 1 - 0.9  # lerp weight
    constants[1] = 0.999
    constants[2] = 1 - 0.999
    constants[3] = lr / (1 - 0.9**t)  # step size
    constants[4] = np.sqrt(1 - 0.999**t)  # sqrt of the second bias correction
    weight, beta2, one_minus_beta2, step_size, correction2 = (
        constants[0], constants[1], constants[2], constants[3], constants[4],
    )  # fmt: skip
    eps = np.empty(1, params.dtype)
    eps[0] = 1e-8
    epsilon = eps[0]
    for i in range(params.shape[0]):
        g = grads[i]
        m = exp_avg[i] + weight * (g - exp_avg[i])
        v = beta2 * exp_avg_sq[i] + one_minus_beta2 * g * g
        exp_avg[i], exp_avg_sq[i] = m, v
        params[i] -= step_size * m / (np.sqrt(v) / correction2 + epsilon)


@numba.njit(cache=True)
def train(epochs, params, grads, exp_avg, exp_avg_sq, step, lr, layout, first_input, local, geometry, pairs):
    """``epochs`` epochs (gradients, then Adam), in one call."""
    index2, index3, index4, pool = geometry
    flat_pairs, mu = pairs
    for _ in range(epochs):
        gradients(params, grads, layout, first_input, local, index2, index3, index4, pool, flat_pairs, mu)
        adam(params, grads, exp_avg, exp_avg_sq, step, lr)
