"""The per-frame device stage of a stream: everything a frame needs on the device, in one object.

:class:`FrameStream` follows the sensor pattern: ``__init__`` validates the configuration and allocates every
buffer (the upload ring, the fused pass with its N_k view, FAST on the frame and on N_k, the per-frame result
history, the read-back banks); :meth:`FrameStream.step` only launches; :meth:`FrameStream.flush` reads a batch of
results back as column arrays. Nothing outside the stage touches its buffers.

Per frame, on the device (``step``):

1. the frame arrives: a device array is used where it lies (no host copy: ``wp.array``, torch, CuPy or anything
   with ``__cuda_array_interface__`` / DLPack); a host frame goes through a pinned staging ring and an upload
   stream, so the upload of frame i + 1 overlaps the work of frame i;
2. :class:`relvis_warp.frames.FramePass`: the sliding-window N_k (Eq. 48), lambda and the map tables (Eq. 55-56),
   the histograms of the frame, of N_k's uint8 view and of every map, the strict-green counts, and the view itself;
3. FAST-9 (:class:`relvis_warp.corners.FastDetector`) on the frame and on N_k's view, if asked for;
4. the frame's results into row ``slot`` of the history (a device counter, so the step's launches never change).

On CUDA steps 2-4 are one CUDA graph, captured after the first frame (which compiles the kernels) for each input
buffer that recurs (the staging ring's, a decoder's ring) and replayed per frame; an input seen for the first time
is copied into the stage's own input buffer, whose graph then replays. A step does no host sync and allocates no
device memory.

``flush`` enqueues the batch's read-back (histogram peaks on the device, then one device-to-host copy per column
into a pinned bank) and returns a handle; its ``result()`` waits for that copy only. So a caller that flushes batch
b + 1 before it reads batch b never stalls the device. :meth:`FrameStream.read` is ``flush().result()``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._arrays import Image, get_device
from .corners import FastDetector
from .frames import FramePass, sensor_map
from .histograms import histogram_peaks
from .kernels import stream as _k

#: channel names of the records by frame layout (``order`` of the frames; one channel is grey)
CHANNEL_NAMES = {"bgr": ("b", "g", "r"), "rgb": ("r", "g", "b"), "bgra": ("b", "g", "r", "a"),
                 "rgba": ("r", "g", "b", "a")}
#: distinct input buffers a stage keeps a CUDA graph for (a decoder's ring, the staging ring)
MAX_GRAPHS = 16


def channel_names(order: str, channels: int) -> tuple[str, ...]:
    """Colour names of a frame's channels: ``("gray",)`` for one channel, else by ``order`` (e.g. b, g, r).

    Args:
        order: the frames' channel order (``"bgr"``, ``"rgb"``, ``"bgra"``, ``"rgba"``; a fourth channel after
            ``"bgr"`` / ``"rgb"`` is alpha).
        channels: channels per pixel, 1, 3 or 4.

    Returns:
        A tuple of ``channels`` names.

    Raises:
        ValueError: an ``order`` that does not name ``channels`` channels.

    Examples:
        >>> from relvis_warp.stream import channel_names
        >>> channel_names("bgr", 3), channel_names("rgb", 1)
        (('b', 'g', 'r'), ('gray',))
    """
    if channels == 1:
        return ("gray",)
    if channels == 4 and order in ("bgr", "rgb"):
        order += "a"  # a fourth channel after B, G, R is alpha
    if order not in CHANNEL_NAMES or len(order) != channels:
        raise ValueError(f"order: {order!r} does not name the {channels} channels of the frames; expected one of "
                         f"{[o for o in CHANNEL_NAMES if len(o) == channels]}")
    return CHANNEL_NAMES[order]


class Batch:
    """A flushed batch of results: :meth:`result` waits for its read-back and returns the columns (once; later
    calls return the same dict). Made by :meth:`FrameStream.flush`.

    Args:
        stage: the stream whose banks hold the batch.
        bank: the read-back bank of the batch (0 or 1).
        n: frames in the batch.
        first: index of the batch's first frame since the start.
        event: the CUDA event recorded after the read-back copies (None on the CPU).

    Raises:
        Nothing beyond Python's own errors (it only keeps its arguments).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.stream import FrameStream
        >>> fs = FrameStream((2, 2), k=2, batch=2, device="cpu")
        >>> fs.step(np.zeros((2, 2), np.uint8))
        >>> batch = fs.flush()
        >>> batch.n, batch.result()["frame"].tolist()
        (1, [0])
    """

    def __init__(self, stage: FrameStream, bank: int, n: int, first: int, event):
        self._stage, self._bank, self.n, self.first, self._event = stage, bank, n, first, event
        self._cols: dict[str, np.ndarray] | None = None

    def result(self) -> dict[str, np.ndarray]:
        """The batch's columns, waiting for their read-back (the first call; later calls return the same dict).

        Returns:
            A dict of NumPy copies, one column per result (see :meth:`FrameStream.flush`).

        Raises:
            Nothing beyond Warp's synchronisation errors.
        """
        if self._cols is None:
            if self._event is not None:
                wp.synchronize_event(self._event)
            self._cols = self._stage._columns(self._bank, self.n, self.first)
        return self._cols


class FrameStream:
    """The per-frame device work of a video stream (see the module docstring).

    Args:
        shape: frame shape ``(H, W, C)`` (C in 1, 3, 4) or ``(H, W)``.
        k: superimposition window in frames (Eq. 48), >= 1.
        n_maps: sensor-map axes M (0..16); :meth:`step` then takes M samples per frame.
        delta, zero, out_of_range, display: as :class:`relvis_warp.frames.FramePass`.
        order: the frames' channel order (``"bgr"``, ``"rgb"``, ``"bgra"``, ``"rgba"``; ignored for C = 1): the
            green test uses it and :attr:`channels` names the result columns by colour.
        fast_threshold: run FAST-9 (suppression on) with this threshold on the frame and on N_k's view; None: off.
        batch: frames between flushes (the history's rows), >= 1.
        keep_first: keep a device copy of the first ``keep_first`` frames (:meth:`first_frames`).
        view: write N_k's uint8 view each frame (always on with FAST, which detects on it); needed for
            :meth:`snapshot`.
        graph: replay the step as a CUDA graph (default: True on CUDA; ignored on the CPU).
        threads: CPU only: the row bands of the pass and of FAST run side by side (default
            :func:`relvis_warp.cpu_threads`).
        device: where the stage runs (default :func:`relvis_warp.default_device`).

    Raises:
        ValueError, TypeError: a bad setting, naming it.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.stream import FrameStream
        >>> fs = FrameStream((4, 4, 3), k=2, n_maps=1, batch=4, device="cpu")
        >>> for v in (10, 20, 40):
        ...     fs.step(np.full((4, 4, 3), v, np.uint8), np.array([1.0]))
        ...
        >>> cols = fs.read()
        >>> cols["frame"].tolist(), cols["k"].tolist()
        ([0, 1, 2], [1, 2, 2])
        >>> cols["peak"].shape, cols["lam"].shape
        ((3, 3), (3, 1))
        >>> fs.channels
        ('b', 'g', 'r')
    """

    def __init__(self, shape, k: int = 2, *, n_maps: int = 0, delta: float = 128.0, zero: str = "previous",
                 out_of_range: str = "black", display: str = "saturate", order: str = "bgr",
                 fast_threshold: int | None = None, batch: int = 32, keep_first: int = 0, view: bool = False,
                 graph: bool | None = None, threads: int | None = None, device=None):
        shape = tuple(int(s) for s in shape)
        if len(shape) == 2:
            shape = shape + (1,)
        if len(shape) != 3 or shape[2] not in (1, 3, 4) or min(shape) < 1:
            raise ValueError(f"shape: expected (H, W) or (H, W, C) with C in (1, 3, 4), got {shape}")
        for name, v, lo in (("batch", batch, 1), ("keep_first", keep_first, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name}: expected an integer >= {lo}, got {v!r}")
        self.shape = shape
        self.device = d = get_device(device)
        self.channels = channel_names(order, shape[2])
        self.batch, self.keep_first = int(batch), int(keep_first)
        self.graphs = bool(graph if graph is not None else True) and d.is_cuda
        self.fast = fast_threshold is not None
        self.fast_threshold = fast_threshold
        self.pass_ = FramePass(shape, k, n_maps=n_maps, delta=delta, zero=zero, out_of_range=out_of_range,
                               display=display, order=order if shape[2] >= 3 else "bgr", write_view=view or self.fast,
                               threads=threads, device=d)
        fp = self.pass_
        self.k, self.n_maps = fp.k, fp.n_maps
        self.n, self.npix = fp.n, fp.npix
        m, mm, c, B = fp.n_maps, max(fp.n_maps, 1), shape[2], self.batch
        self._m, self._c = m, c
        if self.fast:
            self._fast = FastDetector(shape, fast_threshold, True, threads=threads, device=d)
            self._fast_n = FastDetector(shape, fast_threshold, True, threads=threads, device=d)
            found = (self._fast.found, self._fast_n.found)
        else:
            found = (wp.empty(0, dtype=wp.int32, device=d),) * 2
        # the history: one row per frame of the batch, written at the device counter _slot
        self._slot = wp.zeros(1, dtype=wp.int32, device=d)
        self._h_hist = wp.zeros((B, c * 256), dtype=wp.int64, device=d)
        self._h_n = wp.zeros((B, c * 256), dtype=wp.int64, device=d)
        self._h_map = wp.zeros((B, max(m, 1) * c * 256), dtype=wp.int64, device=d)
        self._h_lam = wp.zeros((B, m), dtype=wp.float64, device=d)
        self._h_green = wp.zeros((B, m), dtype=wp.int64, device=d)
        self._h_found = wp.zeros((B, 2), dtype=wp.int32, device=d)
        self._rec_inputs = [self._slot, fp.hist.flatten(), fp.hist_N.flatten(), fp.map_hist.flatten(), fp.lam,
                            fp.green, *found, self._h_hist, self._h_n, self._h_map, self._h_lam, self._h_green,
                            self._h_found]
        self._rec_dim = max(c * 256, m * c * 256, 1)
        # read-back banks (pinned on CUDA): peaks of the three histogram kinds, lambda, green counts, FAST counts
        pin = d.is_cuda
        rows = {"peak": (B, c), "n_peak": (B, c), "map_peak": (B, m, c)}

        def host(shape, dtype):
            return wp.zeros(shape, dtype=dtype, device="cpu", pinned=pin)

        self._banks = []
        for _ in range(2):
            bank = {}
            for name, shp in rows.items():
                bank[name] = host(shp, wp.int64)
                bank[name + "_height"] = host(shp, wp.int64)
            bank.update(lam=host((B, m), wp.float64), green=host((B, m), wp.int64), found=host((B, 2), wp.int32))
            self._banks.append(bank)
        self._outstanding: list[Batch | None] = [None, None]
        self._bank = 0
        # samples: a fixed device buffer the step reads; on CUDA filled from pinned rows (two banks of a batch each,
        # so a row is rewritten only after the device has consumed it: see flush)
        self._dev_s = wp.zeros(mm, dtype=wp.float64, device=d)
        if d.is_cuda:
            self._pin_s = wp.zeros((2, B, mm), dtype=wp.float64, device="cpu", pinned=True)
            self._pin_s_np = self._pin_s.numpy()
            self._pin_s_rows = [[self._pin_s[j, r] for r in range(B)] for j in range(2)]
            # host frames: a pinned staging ring of two and an upload stream
            self._pin_f = [wp.empty(self.n, dtype=wp.uint8, device="cpu", pinned=True) for _ in range(2)]
            self._pin_f_np = [p.numpy() for p in self._pin_f]
            self._dev_f = [wp.empty(self.n, dtype=wp.uint8, device=d) for _ in range(2)]
            self._up = wp.Stream(d)
            self._up_done: list = [None, None]
            self._comp_done: list = [None, None]
            self._in = wp.empty(self.n, dtype=wp.uint8, device=d)  # first-seen device inputs are copied here
        else:
            self._dev_s_np = self._dev_s.numpy()  # aliases the CPU buffer
        self._graph_for: dict[int, tuple] = {}
        self._seen: set[int] = set()
        self._first = wp.zeros((self.keep_first,) + shape, dtype=wp.uint8, device=d) if self.keep_first else None
        self._first_flat = [self._first[i].flatten() for i in range(self.keep_first)] if self.keep_first else []
        self._snap = None
        self._last_inp: wp.array | None = None
        #: frames stepped since the start; frames stepped since the last flush
        self.frames = 0
        self.pending = 0
        self._flushed = 0

    # -- the per-frame step -------------------------------------------------------------------------------------
    def _input(self, frame) -> wp.array:
        """The frame as a flat uint8 array on the stage's device; host frames on CUDA go through the pinned ring."""
        d, n = self.device, self.n
        if isinstance(frame, wp.array) and frame.device == d and frame.dtype == wp.uint8 and frame.is_contiguous:
            if frame.size == n and (frame.ndim == 1 or tuple(frame.shape) in (self.shape, self.shape[:2])):
                return frame.reshape((n,))
        if isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.size == n \
                and frame.shape in (self.shape, self.shape[:2]):
            if d.is_cpu:
                return wp.array(np.ascontiguousarray(frame).reshape(n), dtype=wp.uint8, device=d, copy=False)
            return self._upload(frame)
        img = Image("frame", frame, device=d, ndims=(3,), allow_2d=True)
        if img.shape != self.shape:
            raise ValueError(f"frame: shape {img.shape} does not match the stream's {self.shape}")
        return img.flat

    def _upload(self, frame: np.ndarray) -> wp.array:
        j = self.frames % 2
        if self._up_done[j] is not None:
            wp.synchronize_event(self._up_done[j])  # the staging buffer's upload of two frames ago has finished
        self._pin_f_np[j][:] = frame.reshape(-1)
        if self._comp_done[j] is not None:
            self._up.wait_event(self._comp_done[j])  # the work of two frames ago no longer reads _dev_f[j]
        wp.copy(self._dev_f[j], self._pin_f[j], stream=self._up)
        self._up_done[j] = self._up.record_event()
        wp.get_stream(self.device).wait_event(self._up_done[j])
        return self._dev_f[j]

    def _body(self, inp: wp.array) -> None:
        fp = self.pass_
        fp.update(inp, self._dev_s if self._m else None)
        if self.fast:
            self._fast.detect(inp.reshape(self.shape))
            self._fast_n.detect(fp.view)
        kernels = _k.KERNELS[()]
        wp.launch(kernels.record, dim=self._rec_dim, inputs=self._rec_inputs, device=self.device)
        wp.launch(kernels.advance, dim=1, inputs=[self._slot], device=self.device)

    def step(self, frame, samples=None) -> None:
        """Process one frame. Launches only: no host sync, no device allocation.

        Args:
            frame: ``(H, W, C)`` (or ``(H, W)`` for one channel) uint8, host or device.
            samples: this frame's samples ``(M,)``, one value per map axis (any float; NaN where unknown); None
                when ``n_maps`` is 0.

        Returns:
            None.

        Raises:
            RuntimeError: ``batch`` frames since the last :meth:`flush`.
            ValueError: a frame of another shape, the wrong number of samples.
        """
        if self.pending >= self.batch:
            raise RuntimeError(f"step: {self.batch} frames since the last flush(); flush every batch frames")
        m = self._m
        if m:
            if samples is None:
                raise ValueError(f"samples: {m} map axes need {m} samples per frame, got None")
            s = np.asarray(samples, dtype=np.float64).reshape(-1)
            if s.size != m:
                raise ValueError(f"samples: expected {m} values, got {s.size}")
        j = self._bank
        if self.pending == 0 and self._outstanding[j] is not None:
            # a new batch reuses bank j: its last batch (two flushes ago) must be read and its sample rows consumed
            self._outstanding[j].result()
            self._outstanding[j] = None
        inp = self._input(frame)
        d = self.device
        if m:
            if d.is_cuda:
                self._pin_s_np[j, self.pending, :m] = s
                wp.copy(self._dev_s, self._pin_s_rows[j][self.pending])
            else:
                self._dev_s_np[:m] = s
        if not self.graphs or self.frames == 0:
            self._body(inp)  # the first frame compiles and loads every kernel outside any capture
        else:
            self._replay(inp)
        if d.is_cuda and inp.ptr in (self._dev_f[0].ptr, self._dev_f[1].ptr):
            self._comp_done[self.frames % 2] = wp.get_stream(d).record_event()
        if self.frames < self.keep_first:
            wp.copy(self._first_flat[self.frames], inp)
        self._last_inp = inp
        self.frames += 1
        self.pending += 1

    def _replay(self, inp: wp.array) -> None:
        key = inp.ptr
        g = self._graph_for.get(key)
        if g is None and key in self._seen and len(self._graph_for) < MAX_GRAPHS - 1:
            g = self._graph_for[key] = (self._capture(inp), inp)  # keep inp alive as long as its graph
        if g is None:
            # first sighting: run the graph of the stage's own input buffer on a copy
            self._seen.add(key)
            if len(self._seen) > 64:
                self._seen.clear()
            wp.copy(self._in, inp)
            g = self._graph_for.get(self._in.ptr)
            if g is None:
                g = self._graph_for[self._in.ptr] = (self._capture(self._in), self._in)
        wp.capture_launch(g[0])

    def _capture(self, inp: wp.array):
        with wp.ScopedCapture(device=self.device, force_module_load=False) as cap:
            self._body(inp)
        return cap.graph

    # -- read-back ----------------------------------------------------------------------------------------------
    def flush(self) -> Batch:
        """Enqueue the read-back of the frames since the last flush and start a new batch (no sync).

        Returns:
            a :class:`Batch`; its ``result()`` gives NumPy columns for its ``n`` frames: ``frame`` (int64 indices
            since the start), ``k`` (the window so far, ``min(frame + 1, k)``), ``peak``/``peak_height``,
            ``n_peak``/``n_peak_height`` ``(n, C)`` (the histogram peak of the frame and of N_k's view: lowest bin
            of the largest count), ``map_peak``/``map_peak_height`` ``(n, M, C)``, ``lam`` ``(n, M)`` (Eq. 55),
            ``green`` ``(n, M)`` counts and ``green_ratio`` (share of pixels), and with FAST ``fast_count`` and
            ``fast_count_nk`` ``(n,)`` (corners found on the frame and on N_k's view).

        Raises:
            Nothing beyond Warp's launch and copy errors (a bank's previous batch is read first, which may wait).
        """
        j = self._bank
        if self._outstanding[j] is not None:
            self._outstanding[j].result()  # the bank's previous batch is read before the bank is reused
        n, first = self.pending, self._flushed
        bank = self._banks[j]
        d = self.device
        if n:
            B, c, m = self.batch, self._c, self._m
            for name, h, shp in (("peak", self._h_hist, (B * c, 256)), ("n_peak", self._h_n, (B * c, 256)),
                                 ("map_peak", self._h_map, (B * max(m, 1) * c, 256))):
                if name == "map_peak" and not m:
                    continue
                pos, height = histogram_peaks(h.reshape(shp))
                wp.copy(bank[name], pos, count=n * (shp[0] // B))
                wp.copy(bank[name + "_height"], height, count=n * (shp[0] // B))
            if m:
                wp.copy(bank["lam"], self._h_lam, count=n * m)
                wp.copy(bank["green"], self._h_green, count=n * m)
            wp.copy(bank["found"], self._h_found, count=n * 2)
        self._slot.zero_()
        event = wp.get_stream(d).record_event() if d.is_cuda else None
        out = Batch(self, j, n, first, event)
        self._outstanding[j] = out
        self._bank = 1 - j
        self._flushed += n
        self.pending = 0
        return out

    def read(self) -> dict[str, np.ndarray]:
        """``flush().result()``: the columns of the frames since the last flush (a sync).

        Returns:
            A dict of NumPy columns (see :meth:`flush`).

        Raises:
            Nothing beyond those of :meth:`flush`.
        """
        return self.flush().result()

    def _columns(self, j: int, n: int, first: int) -> dict[str, np.ndarray]:
        bank, c, m = self._banks[j], self._c, self._m
        frame = np.arange(first, first + n, dtype=np.int64)
        out = {"frame": frame, "k": np.minimum(frame + 1, self.k)}
        for name in ("peak", "n_peak"):
            out[name] = bank[name].numpy()[:n].copy()
            out[name + "_height"] = bank[name + "_height"].numpy()[:n].copy()
        out["map_peak"] = bank["map_peak"].numpy()[:n].copy() if m else np.zeros((n, 0, c), np.int64)
        out["map_peak_height"] = bank["map_peak_height"].numpy()[:n].copy() if m else np.zeros((n, 0, c), np.int64)
        out["lam"] = bank["lam"].numpy()[:n].copy()
        out["green"] = bank["green"].numpy()[:n].copy()
        out["green_ratio"] = out["green"] / self.npix
        if self.fast:
            found = bank["found"].numpy()[:n]
            out["fast_count"], out["fast_count_nk"] = found[:, 0].copy(), found[:, 1].copy()
        return out

    # -- what the stage keeps for plots ------------------------------------------------------------------------
    def snapshot(self) -> None:
        """Keep device copies of the last frame, N_k's view and lambda (no sync); :meth:`snapshot_arrays` reads
        them. Needs ``view=True`` (or FAST).

        Returns:
            None.

        Raises:
            RuntimeError: no frame stepped yet, or a stage without N_k's view.
        """
        if self._last_inp is None:
            raise RuntimeError("snapshot: no frame has been stepped yet")
        fp, d = self.pass_, self.device
        if self._snap is None:
            self._snap = {"frame": wp.empty(self.n, dtype=wp.uint8, device=d),
                          "view": wp.empty(self.n, dtype=wp.uint8, device=d),
                          "lam": wp.empty(max(self._m, 1), dtype=wp.float64, device=d), "index": 0}
        wp.copy(self._snap["frame"], self._last_inp)
        wp.copy(self._snap["view"], fp.view.flatten())
        wp.copy(self._snap["lam"], fp.lam)
        self._snap["index"] = self.frames - 1

    def snapshot_arrays(self) -> dict | None:
        """The kept snapshot as host arrays (syncs).

        Returns:
            None if :meth:`snapshot` was never called, else a dict: ``frame`` and ``N`` (N_k's uint8 view)
            ``(H, W, C)`` uint8, ``lam`` ``(M,)`` float64, ``maps`` ``(M, H, W, C)`` uint8 (Eq. 56, computed on the
            stage's device) or None, ``index`` (the frame), ``channels`` (their names).

        Raises:
            Nothing beyond Warp's copy errors.
        """
        if self._snap is None:
            return None
        s = self._snap
        lam = s["lam"].numpy()[: self._m].copy()
        frame = s["frame"].reshape(self.shape)
        maps = sensor_map(frame, lam).numpy().copy() if self._m else None
        return {"frame": frame.numpy().copy(), "N": s["view"].reshape(self.shape).numpy().copy(), "lam": lam,
                "maps": maps, "index": s["index"], "channels": self.channels}

    def first_frames(self) -> wp.array | None:
        """The frames kept from the start.

        Returns:
            The first ``min(keep_first, frames)`` frames ``(F, H, W, C)`` uint8 on the stage's device (a view of its
            buffer), or None (``keep_first=0`` or no frame yet).

        Raises:
            Nothing beyond Warp's own errors.
        """
        if self._first is None or self.frames == 0:
            return None
        return self._first[: min(self.keep_first, self.frames)]


__all__ = ["Batch", "CHANNEL_NAMES", "FrameStream", "channel_names"]
