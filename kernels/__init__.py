"""relvis-warp's Warp kernels and ``wp.func`` helpers (no validation, no allocation: that is ``relvis_warp``'s job).

One registration style, in every module:

* ``_build(*key)`` defines the module's ``@wp.kernel`` objects (and the ``@wp.func`` helpers that depend on the
  key) for one specialisation and returns them in a ``types.SimpleNamespace`` under public names;
* ``KERNELS = KernelTable(_build, keys=...)`` (:mod:`relvis_warp.kernels.registry`) is the module's one table. Its
  key is the specialisation: the Warp scalar type (``KERNELS[wp.float32]``), a tuple such as ``(dtype, channels)``,
  or ``()`` for a module without one. Keys listed at import are compiled-for up front (every dtype overload);
  keys that carry a runtime size (a tile's replica count, a block's shared-memory plan) are built on first lookup
  and kept;
* module-level names are constants (``UPPER_CASE``) and ``@wp.func`` helpers that do not depend on the key (shared
  with other kernel modules, or by every key of the module's own table: Warp refuses one signature defined twice in
  one module); no ``@wp.kernel`` lives at module level, and nothing outside a module touches its ``_private`` names.

The public layer reaches a kernel only as ``KERNELS[key].name``. Helpers used by more than one module live once:

* :mod:`.func_lorentz`: the Lorentz formulas as module-level ``wp.func`` objects, each with a float32 and a float64
  overload (public as ``relvis_warp.func``; a helper module with no ``KERNELS`` of its own);
* :mod:`.common`: ``FLOATS``, flat batch indexing ``flat_index``, the check kernels' ``count_invalid``, NaN-filled
  matrices ``KERNELS[T].nan_m33`` / ``nan_m44``;
* :mod:`.swar`: byte lanes in a uint64, and the raw loads and stores of the CPU loops;
* :mod:`.superimpose`: the Eq. 48 window bookkeeping (``window_advance``);
* :mod:`.sensor_map`: the strict-green test (``strict_green``) and map histograms (``map_hist_zero/add``).
* :mod:`.func_geometry`: the 4D plane rotations, the pinhole projection and Eq. 55-56 as public ``wp.func`` device
  functions (float32 and float64 overloads of one name; no kernels, no ``KERNELS`` table), called by
  :mod:`.rotation`, :mod:`.camera` and :mod:`.sensor_map`.
"""
