"""A minimal reader of MATLAB level-5 MAT-files (``save -v6`` / ``-v7``) for numeric arrays.

Enough for Make3D's ``Position3DGrid`` and NYUv2's ``splits.mat`` without SciPy: numeric, logical
and char arrays, real or complex, stored plain or zlib-compressed (``miCOMPRESSED``), in either
byte order. Cells, structs, objects and sparse arrays are skipped. MATLAB 7.3 files are HDF5 and
need the optional ``h5py`` instead (see ``docs/evaluation.md``).

Format: "MAT-File Format", The MathWorks, section 1 (level 5). A file is a 128-byte header
(116 bytes of text, 8 bytes of subsystem offset, a 2-byte version and the 2-byte endian indicator
``IM``/``MI``) followed by data elements. Each element has an 8-byte tag ``(type, nbytes)`` (or a
4-byte "small element" tag when ``nbytes <= 4``) and its data padded to 8 bytes. A variable is an
``miMATRIX`` element holding sub-elements: array flags, dimensions, name, real part, imaginary
part. MATLAB may store a double array in a narrower integer type; values are cast to the class.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from simdepth.errors import SimdepthError

# Data types (the tag's type field).
MI_INT8, MI_UINT8, MI_INT16, MI_UINT16, MI_INT32, MI_UINT32 = 1, 2, 3, 4, 5, 6
MI_SINGLE, MI_DOUBLE, MI_INT64, MI_UINT64 = 7, 9, 12, 13
MI_MATRIX, MI_COMPRESSED, MI_UTF8, MI_UTF16, MI_UTF32 = 14, 15, 16, 17, 18

_MI_DTYPES: dict[int, str] = {
    MI_INT8: "i1",
    MI_UINT8: "u1",
    MI_INT16: "i2",
    MI_UINT16: "u2",
    MI_INT32: "i4",
    MI_UINT32: "u4",
    MI_SINGLE: "f4",
    MI_DOUBLE: "f8",
    MI_INT64: "i8",
    MI_UINT64: "u8",
    MI_UTF8: "u1",
    MI_UTF16: "u2",
    MI_UTF32: "u4",
}

# Array classes (low byte of the array flags).
MX_CHAR = 4
_MX_DTYPES: dict[int, str] = {
    6: "f8",  # mxDOUBLE
    7: "f4",  # mxSINGLE
    8: "i1",
    9: "u1",
    10: "i2",
    11: "u2",
    12: "i4",
    13: "u4",
    14: "i8",
    15: "u8",
}
_FLAG_COMPLEX = 0x0800
_FLAG_LOGICAL = 0x0200

HEADER_BYTES = 128


class MatFileError(SimdepthError, ValueError):
    """The file is not a level-5 MAT-file this reader handles, or lacks a requested variable."""


def _read_element(buf: bytes, pos: int, endian: str) -> tuple[int, bytes, int]:
    """One data element at ``pos``: ``(type, data, position of the next element)``."""
    if pos + 8 > len(buf):
        raise MatFileError("truncated data element")
    first = int(np.frombuffer(buf, f"{endian}u4", 1, pos)[0])
    if first >> 16:  # small element: nbytes in the upper 16 bits, data in the next 4 bytes
        mi_type, nbytes = first & 0xFFFF, first >> 16
        return mi_type, buf[pos + 4 : pos + 4 + nbytes], pos + 8
    mi_type = first
    nbytes = int(np.frombuffer(buf, f"{endian}u4", 1, pos + 4)[0])
    start, end = pos + 8, pos + 8 + nbytes
    if end > len(buf):
        raise MatFileError("truncated data element")
    if mi_type == MI_COMPRESSED:  # compressed elements are not padded
        return mi_type, buf[start:end], end
    return mi_type, buf[start:end], start + ((nbytes + 7) // 8) * 8


def _numeric(mi_type: int, data: bytes, endian: str) -> np.ndarray:
    if mi_type not in _MI_DTYPES:
        raise MatFileError(f"unsupported data type {mi_type}")
    return np.frombuffer(data, f"{endian}{_MI_DTYPES[mi_type]}")


def _parse_matrix(data: bytes, endian: str) -> tuple[str, np.ndarray | str | None]:
    """``(name, value)`` of an ``miMATRIX`` element; value None for unsupported classes."""
    if not data:  # an empty matrix, e.g. an empty cell entry
        return "", None
    t, flags_data, pos = _read_element(data, 0, endian)
    flags = _numeric(t, flags_data, endian)
    mx_class, is_complex = int(flags[0]) & 0xFF, bool(int(flags[0]) & _FLAG_COMPLEX)
    is_logical = bool(int(flags[0]) & _FLAG_LOGICAL)
    t, dims_data, pos = _read_element(data, pos, endian)
    dims = tuple(int(d) for d in _numeric(t, dims_data, endian))
    t, name_data, pos = _read_element(data, pos, endian)
    name = name_data.decode("latin-1")
    if mx_class not in _MX_DTYPES and mx_class != MX_CHAR:
        return name, None  # cell, struct, object, sparse, function handle
    t, real_data, pos = _read_element(data, pos, endian)
    values = _numeric(t, real_data, endian)
    if mx_class == MX_CHAR:
        chars = values.reshape(dims, order="F")
        if chars.ndim == 2 and chars.shape[0] == 1:
            return name, "".join(chr(int(c)) for c in chars[0])
        return name, chars.astype(np.uint32)
    out = values.astype(_MX_DTYPES[mx_class])
    if is_complex:
        t, imag_data, pos = _read_element(data, pos, endian)
        out = out + 1j * _numeric(t, imag_data, endian).astype(_MX_DTYPES[mx_class])
    out = out.reshape(dims, order="F")
    return name, out.astype(bool) if is_logical else out


def read_mat(path: str | Path, names: list[str] | None = None) -> dict[str, np.ndarray | str]:
    """Variables of a level-5 MAT-file.

    Args:
        path: the ``.mat`` file.
        names: variables to return (all supported ones if None); a missing or unsupported
            requested name raises :class:`MatFileError`.
    Returns:
        ``{name: array}`` with MATLAB's shapes (column-major data, read into NumPy's default
        order), numeric dtype of the MATLAB class; char row vectors as ``str``.
    """
    buf = Path(path).read_bytes()
    if len(buf) < HEADER_BYTES:
        raise MatFileError(f"{path}: too short for a MAT-file")
    text = buf[:116].decode("latin-1", "replace")
    if text.startswith("MATLAB 7.3") or buf[:8] == b"\x89HDF\r\n\x1a\n":
        raise MatFileError(f"{path}: MATLAB 7.3 (HDF5) file; install the optional h5py to read it")
    endian_mark = buf[126:128]
    if endian_mark == b"IM":
        endian = "<"
    elif endian_mark == b"MI":
        endian = ">"
    else:
        raise MatFileError(f"{path}: not a level-5 MAT-file (no endian indicator)")
    wanted = None if names is None else set(names)
    found: dict[str, np.ndarray | str] = {}
    unsupported: set[str] = set()
    pos = HEADER_BYTES
    while pos < len(buf) and (wanted is None or not wanted <= found.keys()):
        mi_type, data, pos = _read_element(buf, pos, endian)
        if mi_type == MI_COMPRESSED:
            inner = zlib.decompress(data)
            mi_type, data, _ = _read_element(inner, 0, endian)
        if mi_type != MI_MATRIX:
            continue
        name, value = _parse_matrix(data, endian)
        if wanted is not None and name not in wanted:
            continue
        if value is None:
            unsupported.add(name)
        else:
            found[name] = value
    if wanted is not None:
        missing = wanted - found.keys()
        if missing:
            kinds = ", ".join(
                f"{n} ({'unsupported class' if n in unsupported else 'missing'})"
                for n in sorted(missing)
            )
            raise MatFileError(f"{path}: {kinds}")
    return found
