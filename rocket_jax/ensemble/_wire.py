"""Modules as plain data: what an ensemble sends to a Dask worker.

No `eqx.Module` is pickled on its way to a worker (a Module that went through
cloudpickle can misbehave under `filter_jit`, and a `jax.Array` comes back on the
default device or as NumPy). Instead `to_plain` turns a tree of this package's Modules
into tagged tuples of strings, numbers and NumPy arrays, and `from_plain` rebuilds the
same Modules on the worker, field by field, exactly as `jax.tree_util` unflattens them
(no `__init__`, no converters): the rebuilt tree has the same structure, static fields
and leaf values, bit for bit, so it compiles to the same program.

Only classes of this package are rebuilt; anything else is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

PACKAGE = "rocket_jax"
_MODULE, _JAX, _NUMPY, _TUPLE = "module", "jax", "numpy", "tuple"


def to_plain(value):
    """`value` (Modules of this package, JAX and NumPy arrays, tuples, scalars, strings,
    None) as tagged tuples of plain data; `TypeError` for anything else."""
    if isinstance(value, eqx.Module):
        cls = type(value)
        if cls.__module__.split(".")[0] != PACKAGE:
            raise TypeError(
                f"cannot send {cls.__module__}.{cls.__qualname__}: not a {PACKAGE} class"
            )
        fields = tuple(
            (field.name, to_plain(getattr(value, field.name)))
            for field in dataclasses.fields(value)
        )
        return (_MODULE, cls.__module__, cls.__qualname__, fields)
    if isinstance(value, jax.Array):
        return (_JAX, np.asarray(value))
    if isinstance(value, np.ndarray):
        return (_NUMPY, value)
    if isinstance(value, tuple | list):
        return (_TUPLE, tuple(to_plain(item) for item in value))
    if value is None or isinstance(value, bool | int | float | str | np.generic):
        return value
    raise TypeError(f"cannot send a {type(value).__name__} to a worker")


def from_plain(plain):
    """The tree `to_plain` described, rebuilt (JAX arrays on the default device)."""
    if not isinstance(plain, tuple):
        return plain
    tag = plain[0]
    if tag == _MODULE:
        _, module_name, qualname, fields = plain
        module = object.__new__(_package_class(module_name, qualname))
        for name, value in fields:
            object.__setattr__(module, name, from_plain(value))
        return module
    if tag == _JAX:
        return jnp.asarray(plain[1])
    if tag == _NUMPY:
        return np.asarray(plain[1])
    if tag == _TUPLE:
        return tuple(from_plain(item) for item in plain[1])
    raise TypeError(f"not a plain tree: tag {tag!r}")


def _package_class(module_name: str, qualname: str) -> type:
    if module_name.split(".")[0] != PACKAGE or "." in qualname:
        raise TypeError(f"refusing to rebuild {module_name}.{qualname}: not a {PACKAGE} class")
    cls = getattr(importlib.import_module(module_name), qualname)
    if not (isinstance(cls, type) and issubclass(cls, eqx.Module)):
        raise TypeError(f"refusing to rebuild {module_name}.{qualname}: not a Module")
    return cls


def digest(plain) -> str:
    """SHA-256 of a plain tree (arrays by dtype, shape and bytes): equal digests, equal
    trees. Workers keep rebuilt jobs under it."""
    sha = hashlib.sha256()

    def feed(node):
        if isinstance(node, np.ndarray):
            sha.update(f"array {node.dtype.str} {node.shape}".encode())
            sha.update(np.ascontiguousarray(node).tobytes())
        elif isinstance(node, tuple):
            sha.update(f"( {len(node)}".encode())
            for item in node:
                feed(item)
        else:
            sha.update(f"{type(node).__name__} {node!r};".encode())

    feed(plain)
    return sha.hexdigest()
