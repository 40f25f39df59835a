"""The one way a kernel module publishes its kernels: a :class:`KernelTable` named ``KERNELS``.

See the package docstring (``relvis_warp.kernels``) for the rule every module follows.
"""

import threading
from collections.abc import Callable, Hashable, Iterable
from types import SimpleNamespace

__all__ = ["KernelTable", "merge_overloads"]


class KernelTable:
    """A module's kernels by specialisation key, each entry a namespace of kernels (and the constants they need).

    ``build(*key)`` (``build(key)`` for a key that is not a tuple, ``build()`` for ``()``) defines the entry's
    ``@wp.kernel`` and ``@wp.func`` objects and returns them in a ``types.SimpleNamespace``. Keys given to the
    constructor are built at import (the dtype overloads: every float dtype, every channel count); any other key
    (one that carries a runtime size, such as a tile's replica count) is built on its first lookup and kept, so
    Warp sees one kernel object per key for the life of the process. Lookups are thread-safe.

    Args:
        build: the module's ``_build`` function.
        keys: the specialisations to build now.

    Raises:
        Whatever ``build`` raises for a key it does not support (``KeyError`` from the table itself never).
    """

    def __init__(self, build: Callable[..., SimpleNamespace], keys: Iterable[Hashable] = ()):
        self._build = build
        self._entries: dict = {}
        self._lock = threading.Lock()
        for key in keys:
            self[key]

    def __getitem__(self, key: Hashable) -> SimpleNamespace:
        entry = self._entries.get(key)
        if entry is not None:
            return entry
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                entry = self._build(*key) if isinstance(key, tuple) else self._build(key)
                self._entries[key] = entry
            return entry

    def built(self) -> tuple:
        """The keys built so far, in build order."""
        return tuple(self._entries)

    def __repr__(self) -> str:
        return f"KernelTable({self._build.__module__}, built={list(self._entries)!r})"


def merge_overloads(first: dict, *others: dict) -> dict:
    """One Warp ``Function`` per name, with an overload per table: each function of ``others`` (by name) is added to
    ``first``'s (``Function.add_overload``). Warp merges same-named ``@wp.func`` definitions only within one scope, so
    a factory that defines a module's device functions once per dtype needs this to give users one name.

    Args:
        first: ``{name: wp.Function}`` of one specialisation (e.g. one dtype).
        *others: tables of the same names for the other specialisations.

    Returns:
        ``first``, its functions now carrying every overload.

    Raises:
        KeyError: a table without one of ``first``'s names.
    """
    for other in others:
        for name, f in first.items():
            f.add_overload(other[name])
    return first
