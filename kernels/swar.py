"""Byte-lane arithmetic in a uint64 (SWAR: eight uint8 lanes, or four uint16 / two uint32 lanes), and raw loads.

Warp's CPU backend compiles each kernel to scalar C++: a loop over bytes costs tens of instructions a byte (index
arithmetic with strides, widening). These helpers let a CPU row kernel work on eight bytes at once with plain
64-bit integer operations, exactly (every lane is computed as its scalar form would be; no lane carries into the
next). Loads and stores take a byte or element offset into a contiguous array and need no alignment (memcpy on the
CPU; the CUDA form assembles bytes, so these also compile, slower, for a module that also runs on CUDA). The raw
accessors of the kernel modules live here too: single bytes and words without stride arithmetic, and row addresses
hoisted out of a CPU kernel's loops.

Lane i of a word is bits ``[8 i, 8 i + 8)`` (byte i in memory order: little endian, as every Warp target is).
"""

import warp as wp

__all__ = [
    "absdiff8", "byte_at", "byte_at_row", "inc", "lane8", "lane16", "lane32", "ld8", "ld8_row", "ld16", "ld32",
    "lookup8", "narrow16", "narrow32", "ptr_inc64", "ptr_load_u8", "ptr_load_u32", "ptr_row_i64", "ptr_row_u8",
    "ptr_row_u32", "sat16", "sat32", "set_word", "st8", "st8_row", "st16", "st32", "widen16", "widen32", "word_at",
    "zero32", "zero_bytes",
]

# -- raw loads and stores (contiguous arrays; offsets in elements of the array's dtype) --------------------------

_LOAD = """
#if defined(__CUDA_ARCH__)
const unsigned char* p = reinterpret_cast<const unsigned char*>(a.data) + {scale} * (long long)i;
wp::uint64 v = 0;
for (int j = 0; j < 8; ++j) v |= (wp::uint64)p[j] << (8 * j);
return v;
#else
wp::uint64 v;
__builtin_memcpy(&v, reinterpret_cast<const char*>(a.data) + {scale} * (long long)i, 8);
return v;
#endif
"""

_STORE = """
#if defined(__CUDA_ARCH__)
unsigned char* p = reinterpret_cast<unsigned char*>(a.data) + {scale} * (long long)i;
for (int j = 0; j < 8; ++j) p[j] = (unsigned char)(v >> (8 * j));
#else
__builtin_memcpy(reinterpret_cast<char*>(a.data) + {scale} * (long long)i, &v, 8);
#endif
"""


@wp.func_native(_LOAD.format(scale=1))
def ld8(a: wp.array(dtype=wp.uint8), i: int) -> wp.uint64:
    """Bytes ``a[i : i + 8]`` as one word."""
    ...


@wp.func_native(_STORE.format(scale=1))
def st8(a: wp.array(dtype=wp.uint8), i: int, v: wp.uint64):
    """``a[i : i + 8]`` = the bytes of ``v``."""
    ...


@wp.func_native(_LOAD.replace("a.data)", "a.data + r * a.strides[0])").format(scale=1))
def ld8_row(a: wp.array2d(dtype=wp.uint8), r: int, i: int) -> wp.uint64:
    """Bytes ``a[r, i : i + 8]`` (a row-major 2-D array whose rows are contiguous)."""
    ...


@wp.func_native(_STORE.replace("a.data)", "a.data + r * a.strides[0])").format(scale=1))
def st8_row(a: wp.array2d(dtype=wp.uint8), r: int, i: int, v: wp.uint64):
    """``a[r, i : i + 8]`` = the bytes of ``v``."""
    ...


@wp.func_native(_LOAD.format(scale=2))
def ld16(a: wp.array(dtype=wp.uint16), i: int) -> wp.uint64:
    """``a[i : i + 4]`` as four uint16 lanes."""
    ...


@wp.func_native(_STORE.format(scale=2))
def st16(a: wp.array(dtype=wp.uint16), i: int, v: wp.uint64):
    ...


@wp.func_native(_LOAD.format(scale=4))
def ld32(a: wp.array(dtype=wp.uint32), i: int) -> wp.uint64:
    """``a[i : i + 2]`` as two uint32 lanes."""
    ...


@wp.func_native(_STORE.format(scale=4))
def st32(a: wp.array(dtype=wp.uint32), i: int, v: wp.uint64):
    ...


@wp.func_native("return reinterpret_cast<const unsigned char*>(a.data)[i];")
def byte_at(a: wp.array(dtype=wp.uint8), i: int) -> int:
    """``a[i]`` of a contiguous uint8 array, as an int (no stride multiplication)."""
    ...


@wp.func_native("return reinterpret_cast<const unsigned char*>(a.data + r * a.strides[0])[i];")
def byte_at_row(a: wp.array2d(dtype=wp.uint8), r: int, i: int) -> int:
    """``a[r, i]`` of a 2-D uint8 array with contiguous rows, as an int."""
    ...


@wp.func_native("reinterpret_cast<int*>(a.data)[i] += 1;")
def inc(a: wp.array(dtype=wp.int32), i: int):
    """``a[i] += 1`` of a contiguous int32 array (a plain increment: the array belongs to one CPU thread)."""
    ...


@wp.func_native("return reinterpret_cast<const wp::uint64*>(a.data)[i];")
def word_at(a: wp.array(dtype=wp.uint64), i: int) -> wp.uint64:
    """``a[i]`` (contiguous)."""
    ...


@wp.func_native("reinterpret_cast<wp::uint64*>(a.data)[i] = v;")
def set_word(a: wp.array(dtype=wp.uint64), i: int, v: wp.uint64):
    """``a[i] = v`` (contiguous)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
for (int j = 0; j < n; ++j) reinterpret_cast<unsigned char*>(a.data)[i + j] = 0;
#else
if (n > 0) __builtin_memset(reinterpret_cast<unsigned char*>(a.data) + i, 0, (size_t)n);
#endif
""")
def zero_bytes(a: wp.array(dtype=wp.uint8), i: int, n: int):
    """``a[i : i + n] = 0`` (contiguous)."""
    ...


# -- raw rows: a row's address hoisted out of a loop, then loads and increments through it (no stride
# multiplication per element; CPU kernels whose rows are 2-D array rows)

@wp.func_native("return (wp::uint64)((const char*)a.data + (wp::int64)t * a.strides[0]);")
def ptr_row_u8(a: wp.array2d(dtype=wp.uint8), t: int) -> wp.uint64:
    """Address of row t of a 2-D uint8 array (row stride 0: every row is row 0)."""
    ...


@wp.func_native("return (wp::uint64)((const char*)a.data + (wp::int64)t * a.strides[0]);")
def ptr_row_u32(a: wp.array2d(dtype=wp.uint32), t: int) -> wp.uint64:
    """Address of row t of a 2-D uint32 array."""
    ...


@wp.func_native("return (wp::uint64)((const char*)a.data + (wp::int64)t * a.strides[0]);")
def ptr_row_i64(a: wp.array2d(dtype=wp.int64), t: int) -> wp.uint64:
    """Address of row t of a 2-D int64 array."""
    ...


@wp.func_native("return reinterpret_cast<const wp::uint8*>(p)[i];")
def ptr_load_u8(p: wp.uint64, i: int) -> wp.uint8:
    """Byte ``i`` of the row at address ``p``."""
    ...


@wp.func_native("return reinterpret_cast<const wp::uint32*>(p)[i];")
def ptr_load_u32(p: wp.uint64, i: int) -> wp.uint32:
    """uint32 ``i`` of the row at address ``p``."""
    ...


@wp.func_native("reinterpret_cast<wp::int64*>(p)[i] += 1;")
def ptr_inc64(p: wp.uint64, i: int):
    """Count one at int64 ``i`` of the counts at ``p`` (CPU only: a plain read-modify-write)."""
    ...


# -- byte lanes ---------------------------------------------------------------------------------------------------

@wp.func_native("""
const wp::uint64 H = 0x8080808080808080ull;
// per-lane a - b mod 256 (no borrow crosses a lane), then each lane's borrow (its top bit: a < b)
const wp::uint64 d = ((a | H) - (b & ~H)) ^ ((a ^ ~b) & H);
const wp::uint64 lt = (((~a & b) | (~(a ^ b) & d)) & H) >> 7;
// lanes with a < b: 256 - d = (d ^ 0xFF) + 1, which stays inside the lane (d >= 1 there)
return (d ^ (lt * 0xFFull)) + lt;
""")
def absdiff8(a: wp.uint64, b: wp.uint64) -> wp.uint64:
    """``|a - b|`` per byte lane (Eq. 48's max - min)."""
    ...


@wp.func_native("""
wp::uint64 x = v & 0xFFFFFFFFull;
x = (x | (x << 16)) & 0x0000FFFF0000FFFFull;
return (x | (x << 8)) & 0x00FF00FF00FF00FFull;
""")
def widen16(v: wp.uint64) -> wp.uint64:
    """The low four byte lanes of ``v`` as four uint16 lanes."""
    ...


@wp.func_native("""
const wp::uint64 x = v & 0xFFFFull;
return (x | (x << 24)) & 0x000000FF000000FFull;
""")
def widen32(v: wp.uint64) -> wp.uint64:
    """The low two byte lanes of ``v`` as two uint32 lanes."""
    ...


@wp.func_native("""
wp::uint64 x = v & 0x00FF00FF00FF00FFull;
x = (x | (x >> 8)) & 0x0000FFFF0000FFFFull;
return (x | (x >> 16)) & 0xFFFFFFFFull;
""")
def narrow16(v: wp.uint64) -> wp.uint64:
    """Four uint16 lanes (their low bytes) as the low four byte lanes."""
    ...


@wp.func_native("""
const wp::uint64 x = v & 0x000000FF000000FFull;
return (x | (x >> 24)) & 0xFFFFull;
""")
def narrow32(v: wp.uint64) -> wp.uint64:
    """Two uint32 lanes (their low bytes) as the low two byte lanes."""
    ...


@wp.func_native("""
// a lane > 255 has a non-zero high byte: its low byte becomes 0xFF
const wp::uint64 hi = (v >> 8) & 0x00FF00FF00FF00FFull;
const wp::uint64 big = ((hi + 0x00FF00FF00FF00FFull) >> 8) & 0x0001000100010001ull;
return (v & 0x00FF00FF00FF00FFull) | (big * 0xFFull);
""")
def sat16(v: wp.uint64) -> wp.uint64:
    """``min(lane, 255)`` per uint16 lane."""
    ...


@wp.func_native("""
const wp::uint64 hi = (v >> 8) & 0x00FFFFFF00FFFFFFull;
const wp::uint64 big = ((hi + 0x00FFFFFF00FFFFFFull) >> 24) & 0x0000000100000001ull;
return (v & 0x000000FF000000FFull) | (big * 0xFFull);
""")
def sat32(v: wp.uint64) -> wp.uint64:
    """``min(lane, 255)`` per uint32 lane."""
    ...


@wp.func_native("return (v >> (8 * i)) & 0xFFull;")
def lane8(v: wp.uint64, i: int) -> int:
    """Byte lane ``i`` of ``v``."""
    ...


@wp.func_native("return (v >> (16 * i)) & 0xFFFFull;")
def lane16(v: wp.uint64, i: int) -> wp.uint32:
    """uint16 lane ``i`` of ``v``."""
    ...


@wp.func_native("return (v >> (32 * i)) & 0xFFFFFFFFull;")
def lane32(v: wp.uint64, i: int) -> wp.uint32:
    """uint32 lane ``i`` of ``v``."""
    ...


@wp.func_native("""
const unsigned char* t = reinterpret_cast<const unsigned char*>(lut.data + m * lut.strides[0]);
wp::uint64 r = 0;
for (int j = 0; j < 8; ++j) r |= (wp::uint64)t[(v >> (8 * j)) & 0xFF] << (8 * j);
return r;
""")
def lookup8(lut: wp.array2d(dtype=wp.uint8), m: int, v: wp.uint64) -> wp.uint64:
    """Row ``m`` of a ``(M, 256)`` table applied to each byte lane of ``v`` (Eq. 56 on eight bytes)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
for (int j = 0; j < n; ++j) a.data[j] = 0;
#else
__builtin_memset(a.data, 0, sizeof(int) * (size_t)n);
#endif
""")
def zero32(a: wp.array(dtype=wp.int32), n: int):
    """``a[:n] = 0`` of a contiguous int32 array."""
    ...
