"""relvis_warp._arrays: Warp start-up (init, quiet output), device resolution, array kinds in and out, dtype rules.

Start-up behaviour is per process, so those tests run small scripts in fresh interpreters (all at once, in one
module-scoped fixture) and read what they printed.
"""

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES

import relvis_warp as rv
from relvis_warp._arrays import Call, get_device
from relvis_warp.errors import NotDifferentiableError, RelvisError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BANNER = f"Warp {wp.config.version} initialized"
ON_CPU = pytest.mark.skipif("cpu" not in DEVICES, reason="needs Warp's CPU compiler")
BOOST = "rv.boost([[1, 0, 0, 0]], [0.5, 0, 0])"


def _has(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


# -- fresh processes -------------------------------------------------------------------------------------------

SCRIPTS = {
    # the library's default: nothing on stdout or stderr
    "quiet": (f"import relvis_warp as rv; {BOOST}", {}),
    # the user chose a log level before importing relvis_warp: it stands
    "level_before": (f"import warp as wp; wp.config.log_level = wp.LOG_DEBUG; import relvis_warp as rv; {BOOST}; "
                     "print('level', wp.config.log_level)", {}),
    # ... or after importing it, before the first call
    "level_after": (f"import relvis_warp as rv, warp as wp; wp.config.log_level = wp.LOG_INFO; {BOOST}", {}),
    "env_opt_out": (f"import relvis_warp as rv; {BOOST}", {"RELVIS_WARP_QUIET": "0"}),
    # Warp initialised by the user first: their settings are left alone
    "user_init": (f"import warp as wp; wp.init(); import relvis_warp as rv; {BOOST}; "
                  "print('level', wp.config.log_level)", {}),
    # the first call in a process converts a DLPack producer (wp.from_dlpack needs the runtime); then the default
    # device, as Warp starts up, and inside a ScopedDevice
    "first_call": ("import numpy as np, relvis_warp as rv, warp as wp\n"
                   "class P:\n"
                   "    def __init__(self, a): self.a = a\n"
                   "    def __dlpack__(self, **kw): return self.a.__dlpack__(**kw)\n"
                   "    def __dlpack_device__(self): return self.a.__dlpack_device__()\n"
                   "print(rv.to_numpy(P(np.arange(3.0))).tolist())\n"
                   "print(rv.default_device(), wp.is_cuda_available())\n"
                   "with wp.ScopedDevice('cpu'): print(rv.default_device())", {}),
}
if _has("torch"):
    # the first call in a process takes a torch tensor through read_arg before any Call (wp.from_torch)
    SCRIPTS["torch_first"] = ("import torch, relvis_warp as rv; "
                              "h = rv.histogram(torch.full((4, 5, 3), 7, dtype=torch.uint8)); "
                              "print(type(h).__name__, int(h[0, 7]))", {})


@pytest.fixture(scope="module")
def fresh():
    """Every script of :data:`SCRIPTS` run in its own interpreter, two at a time (more only thrash on 2 cores):
    name -> (rc, stdout, stderr)."""
    base = {k: v for k, v in os.environ.items() if k != "RELVIS_WARP_QUIET"}

    def run(item):
        name, (code, extra) = item
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**base, **extra}, capture_output=True,
                           text=True, stdin=subprocess.DEVNULL, timeout=180)
        return name, (r.returncode, r.stdout, r.stderr)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(run, SCRIPTS.items()))


def _ok(fresh, name):
    rc, so, se = fresh[name]
    assert rc == 0, f"{name} exited {rc}:\n{so}\n{se}"
    return so, se


@pytest.mark.skipif(not DEVICES, reason="no device can run kernels")
def test_import_makes_warp_quiet(fresh):
    so, se = _ok(fresh, "quiet")
    assert so == "" and se == ""


@pytest.mark.skipif(not DEVICES, reason="no device can run kernels")
@pytest.mark.parametrize("name", ["level_before", "level_after", "env_opt_out", "user_init"])
def test_warp_output_kept_when_configured(fresh, name):
    so, _ = _ok(fresh, name)
    assert BANNER in so
    if name == "env_opt_out" or name == "user_init":
        assert "Module relvis_warp.kernels.lorentz" in so
    if name == "level_before":
        assert f"level {wp.LOG_DEBUG}" in so
    if name == "user_init":
        assert f"level {wp.LOG_INFO}" in so  # relvis_warp did not touch it


@ON_CPU
def test_first_call_converts_dlpack(fresh):
    so, _ = _ok(fresh, "first_call")
    assert so.splitlines()[0] == "[0.0, 1.0, 2.0]"


@ON_CPU
@pytest.mark.skipif(not _has("torch"), reason="needs torch")
def test_first_call_converts_torch(fresh):
    so, _ = _ok(fresh, "torch_first")
    assert so.strip() == "Tensor 20"


@ON_CPU
def test_default_device_in_a_fresh_process(fresh):
    so, _ = _ok(fresh, "first_call")
    (first, cuda), scoped = so.splitlines()[1].split(), so.splitlines()[2]
    assert first == ("cuda:0" if cuda == "True" else "cpu")
    assert scoped == "cpu"  # ScopedDevice wins over the initial default, CUDA or not


# -- default device --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("dev", DEVICES)
def test_default_device_follows_scoped_device(dev):
    with wp.ScopedDevice(dev):
        assert rv.default_device() == dev
        assert str(get_device(None)) == dev
        assert str(Call(None, {"x": (np.zeros((2, 4)), (4,))}).device) == dev
        assert rv.Superimposer((2, 3, 1), 2).device == wp.get_device(dev)
        # device-resident arguments still decide over the default
        for other in DEVICES:
            x = wp.zeros((2, 4), dtype=wp.float64, device=other)
            assert str(rv.boost(x, [0.1, 0, 0]).device) == other


@pytest.mark.parametrize("dev", DEVICES)
def test_default_device_follows_set_device(dev):
    saved = wp.get_device()
    try:
        wp.set_device(dev)
        assert rv.default_device() == dev
        assert str(Call(None, {"x": (1.0, ())}).device) == dev
    finally:
        wp.set_device(saved)
    assert rv.default_device() == str(saved)


# -- device= ---------------------------------------------------------------------------------------------------

def test_warp_device_objects(device):
    d = wp.get_device(device)
    assert get_device(d) is d
    x = np.zeros((3, 4))
    np.testing.assert_array_equal(rv.boost(x, [0.5, 0, 0], device=d), rv.boost(x, [0.5, 0, 0], device=device))
    assert rv.Superimposer((4, 4, 3), 3, device=d).device == d


def test_torch_device_objects(device):
    torch = pytest.importorskip("torch")
    tdev = torch.device("cpu") if device == "cpu" else torch.device("cuda", int(device.split(":")[1]))
    assert get_device(tdev) == wp.get_device(device)
    np.testing.assert_array_equal(rv.lorentz_factor([[0.6, 0, 0]], device=tdev), [1.25])
    assert rv.FastDetector((16, 16, 1), device=tdev).device == wp.get_device(device)
    h = rv.histogram(np.zeros((4, 4, 1), np.uint8), device=tdev)
    assert h[0, 0] == 16


def test_torch_cuda_without_index():
    torch = pytest.importorskip("torch")
    if wp.is_cuda_available() and torch.cuda.is_available():
        assert get_device(torch.device("cuda")) == wp.get_device(f"cuda:{torch.cuda.current_device()}")
    elif not wp.is_cuda_available():
        with pytest.raises(ValueError, match=r"device: unknown or unavailable device device\(type='cuda'\)"):
            get_device(torch.device("cuda"))


def test_bad_devices():
    torch = pytest.importorskip("torch")
    with pytest.raises(ValueError, match="device: torch device 'meta' has no Warp equivalent"):
        rv.boost(np.zeros((1, 4)), np.zeros(3), device=torch.device("meta"))
    with pytest.raises(ValueError, match=r"device: unknown or unavailable device 'cuda:99' \(have \["):
        get_device("cuda:99")
    with pytest.raises(ValueError, match="device: unknown or unavailable device 3"):
        get_device(3)


# -- torch autograd --------------------------------------------------------------------------------------------

def _torch_on(device):
    torch = pytest.importorskip("torch")
    if device.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("torch has no CUDA")
    return torch, ("cuda" if device.startswith("cuda") else "cpu")


def test_requires_grad_raises(device):
    torch, tdev = _torch_on(device)
    x = torch.zeros(3, 4, dtype=torch.float64, device=tdev, requires_grad=True)
    beta = torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64, device=tdev)
    with pytest.raises(NotDifferentiableError, match=r"^x requires grad; relvis_warp functions are not "
                                                     r"differentiable yet: pass x\.detach\(\)"):
        rv.boost(x, beta)
    with pytest.raises(TypeError, match="beta requires grad"):
        rv.lorentz_factor(beta.clone().requires_grad_())
    with pytest.raises(RelvisError, match="out requires grad"):
        rv.boost(x.detach(), beta, out=torch.zeros(3, 4, dtype=torch.float64, device=tdev, requires_grad=True))
    # a non-leaf in the graph too
    with pytest.raises(NotDifferentiableError, match="x requires grad"):
        rv.boost(x * 2, beta)


def test_detached_and_no_grad_work(device):
    torch, tdev = _torch_on(device)
    x = torch.ones(3, 4, dtype=torch.float64, device=tdev, requires_grad=True)
    beta = torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64, device=tdev)
    want = rv.boost(np.ones((3, 4)), [0.5, 0, 0], device="cpu") if "cpu" in DEVICES else None
    y = rv.boost(x.detach(), beta)
    with torch.no_grad():
        z = rv.boost(x, beta)
    assert not y.requires_grad and not z.requires_grad
    assert torch.equal(y, z)
    if want is not None:
        np.testing.assert_allclose(y.cpu().numpy(), want, rtol=1e-15)
    np.testing.assert_array_equal(rv.to_numpy(x), np.ones((3, 4)))  # reading values back is fine


def test_warp_arrays_with_requires_grad_work(device):
    x = wp.array(np.ones((2, 4)), dtype=wp.float64, device=device, requires_grad=True)
    y = rv.boost(x, [0.5, 0, 0])
    np.testing.assert_allclose(y.numpy()[:, 0], 1 / np.sqrt(3), rtol=1e-15)


def test_0d_torch_tensors(device):
    torch, tdev = _torch_on(device)
    psi = torch.tensor(0.3, dtype=torch.float64, device=tdev)
    R = rv.rotation4d(psi, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert isinstance(R, torch.Tensor) and R.shape == (4, 4) and R.device.type == tdev
    np.testing.assert_array_equal(R.cpu().numpy(), rv.rotation4d(np.float64(0.3), 0.0, 0.0, 0.0, 0.0, 0.0,
                                                                 device=device))
    assert rv.to_numpy(psi).shape == ()


# -- JAX -------------------------------------------------------------------------------------------------------

def _jax_on(device):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    platform = "cpu" if device == "cpu" else "gpu"
    try:
        jdev = jax.devices(platform)[0 if device == "cpu" else int(device.split(":")[1])]
    except (RuntimeError, IndexError):
        pytest.skip(f"JAX has no {platform} device for {device}")
    return jax, jnp, jdev


def test_jax_in_jax_out(device, rng):
    jax, jnp, jdev = _jax_on(device)
    x = rng.normal(size=(6, 4)).astype(np.float32)
    beta = np.array([0.5, -0.2, 0.1], np.float32)
    y = rv.boost(jax.device_put(x, jdev), jax.device_put(beta, jdev))
    assert isinstance(y, jax.Array) and y.dtype == jnp.float32 and y.shape == (6, 4) and y.devices() == {jdev}
    np.testing.assert_array_equal(np.asarray(y), rv.boost(x, beta, device=device))
    g = rv.lorentz_factor(jax.device_put(np.float32(0.6), jdev))  # a 0-d speed
    assert isinstance(g, jax.Array) and g.shape == () and float(g) == pytest.approx(1.25, rel=1e-6)
    img = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    h = rv.histogram(jax.device_put(img, jdev))
    assert isinstance(h, jax.Array) and h.devices() == {jdev}
    np.testing.assert_array_equal(np.asarray(h), [np.bincount(img[..., c].ravel(), minlength=256) for c in range(3)])
    frames = rng.integers(0, 256, (3, 4, 5, 1), dtype=np.uint8)
    n = rv.superimpose(jax.device_put(frames, jdev))
    assert isinstance(n, jax.Array)
    np.testing.assert_array_equal(np.asarray(n), rv.superimpose(frames, device=device))


def test_jax_out_is_refused(device):
    jax, jnp, jdev = _jax_on(device)
    x = jax.device_put(np.zeros((2, 4), np.float32), jdev)
    with pytest.raises(TypeError, match="out: JAX arrays are immutable"):
        rv.boost(x, np.zeros(3, np.float32), out=jax.device_put(np.zeros((2, 4), np.float32), jdev))
    with pytest.raises(TypeError, match="out: JAX arrays are immutable"):
        rv.histogram(jax.device_put(np.zeros((2, 2, 1), np.uint8), jdev),
                     out=jax.device_put(np.zeros((1, 256), np.int32), jdev))


# -- dtypes and byte orders ------------------------------------------------------------------------------------

def test_big_endian_integer_images(device, rng):
    img = rng.integers(0, 1000, (6, 5, 1)).astype(">u2")
    h = rv.histogram(img, bins=10, range=(0, 1000), device=device)
    np.testing.assert_array_equal(h[0], np.bincount(img.astype(np.int64).ravel() // 100, minlength=10))
    out = np.zeros((1, 10), np.dtype(np.int64).newbyteorder("S"))
    with pytest.raises(TypeError, match="out: byte order of dtype .* is not native"):
        rv.histogram(img, bins=10, range=(0, 1000), out=out, device=device)


def test_integer_arrays_in_float_functions(device):
    """Exact casts are accepted in every float function (here rotation and camera), lossy ones named."""
    R = rv.rotation4d(np.array([0, 1], np.int64), 0, 0, 0, 0, 0, device=device)
    np.testing.assert_array_equal(R, rv.rotation4d(np.array([0.0, 1.0]), 0, 0, 0, 0, 0, device=device))
    K = rv.intrinsics_from_pixels(np.array([800], np.int32), np.array([800], np.int16), 320, 240, device=device)
    assert K.dtype == np.float64 and K.shape == (1, 3, 3) and K[0, 0, 0] == 800.0
    with pytest.raises(TypeError, match="psi: uint64 value 18446744073709551615 does not convert exactly"):
        rv.rotation4d(np.array([2**64 - 1], np.uint64), 0, 0, 0, 0, 0, device=device)
    with pytest.raises(TypeError, match=r"psi: int64 value 16777217 does not convert exactly to float32"):
        rv.rotation4d(np.array([2**24 + 1]), np.zeros(1, np.float32), 0, 0, 0, 0, device=device)
