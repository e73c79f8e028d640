"""The one check of weight vectors and actions that ``PathProblem.evaluate`` and the envs' ``step`` share.

:func:`real_array` refuses what is not an array of real numbers (objects, strings, bools, complex
numbers) with one message for every entry point; :func:`check_weights` adds the shape, finiteness and
bounds checks of NURBS weights.

>>> real_array([1, 2.5], "weights").dtype
dtype('float64')
>>> real_array(["1", "2"], "action")
Traceback (most recent call last):
...
ValueError: action must be an array of real numbers (int or float); got dtype <U1
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["check_weights", "real_array"]

_REAL_TORCH = (torch.float16, torch.bfloat16, torch.float32, torch.float64,
               torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8)


def real_array(value, name: str) -> np.ndarray | Tensor:
    """``value`` as a float64 numpy array, or a torch tensor of a real dtype left as it is.

    Raises:
        ValueError: an object, string, bool or complex array (or anything numpy cannot read as an
            array), naming ``name`` and the dtype given; a sparse (or other non-strided) tensor, naming
            its layout.
    """
    if isinstance(value, Tensor):
        if value.layout != torch.strided:
            layout = str(value.layout).removeprefix("torch.")
            raise ValueError(f"{name} must be a dense array (a strided tensor); got a tensor of layout {layout} "
                             "(convert it with .to_dense())")
        if value.dtype not in _REAL_TORCH:
            dtype = str(value.dtype).removeprefix("torch.")  # spelt as numpy spells it: one message
            raise ValueError(f"{name} must be an array of real numbers (int or float); got dtype {dtype}")
        return value
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as err:  # ragged lists
        raise ValueError(f"{name} must be an array of real numbers (int or float); got {value!r}") from err
    if array.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be an array of real numbers (int or float); got dtype {array.dtype}")
    return array.astype(np.float64)


def check_weights(weights, dim: int, bounds: tuple[np.ndarray, np.ndarray], dtype: torch.dtype,
                  device: torch.device | str) -> Tensor:
    """Weights (B, dim) as a tensor of ``dtype`` on ``device``, checked.

    Args:
        weights: (B, dim) or (dim,) real numbers (numpy, torch, nested lists).
        dim: the number of weights D.
        bounds: (lower (D,), upper (D,)); every weight must lie in [lower, upper].
        dtype, device: of the tensor returned.

    Returns:
        (B, dim) tensor (B = 1 for a (dim,) input), never sharing memory with ``weights`` (a result that holds
        it stays as computed when the caller's array changes; gradients still flow through the copy).

    Raises:
        ValueError: not real numbers, a wrong shape, a non-finite or an out-of-bounds value; the
            message names ``weights``, the expectation and what was given.
    """
    name = "weights"
    weights = real_array(weights, name)
    given = tuple(weights.shape)
    if len(given) == 1:
        weights = weights[None]
    if len(given) not in (1, 2) or given[-1] != dim or (len(given) == 2 and given[0] == 0):
        raise ValueError(f"{name} must have shape (B, {dim}) or ({dim},) with B >= 1; got shape {given}")
    lo, hi = float(bounds[0][0]), float(bounds[1][0])
    # One pass for the common case: min and max inside the bounds (NaN fails both comparisons); the
    # diagnosis below runs only on failure. Float64 numpy input is checked before the (exact) conversion.
    if isinstance(weights, np.ndarray) and dtype == torch.float64:
        inside = lo <= weights.min() and weights.max() <= hi
        w = torch.from_numpy(weights).to(device=device)
    else:  # numpy input was copied by real_array; a tensor is copied here
        w = (torch.from_numpy(weights) if isinstance(weights, np.ndarray) else weights).to(
            device=device, dtype=dtype, copy=isinstance(weights, Tensor))
        smallest, largest = torch.aminmax(w)
        inside = lo <= smallest.item() and largest.item() <= hi
    if not inside:
        _diagnose(w, name, lo, hi)
    return w


def _diagnose(w: Tensor, name: str, lo: float, hi: float) -> None:
    """Raise the ``ValueError`` for weights that are not all finite and inside [lo, hi]."""
    finite = torch.isfinite(w)
    if not bool(finite.all()):
        bad = (~finite).nonzero()[0].tolist()
        raise ValueError(f"{name} must be finite; got {w[bad[0], bad[1]].item()!r} at index {tuple(bad)}")
    bad = ((w < lo) | (w > hi)).nonzero()[0].tolist()
    raise ValueError(
        f"{name} must lie in the bounds [{lo:g}, {hi:g}]; got {w[bad[0], bad[1]].item()!r} at index {tuple(bad)}"
    )
