"""The self-describing offline artefact format (coefficient tables, ankle parameters, ...).

An artefact is a JSON header plus named numeric arrays, in one of two containers chosen by the
file extension:

``.npz``
    a zip archive (members stored uncompressed) of ``.npy`` members written with
    ``numpy.lib.format``: one per array, plus ``__header__.npy``, a ``uint8`` array holding the
    UTF-8 JSON header. Loaded with ``allow_pickle=False``; object arrays are refused.
``.json``
    ``{"header": {...}, "arrays": {name: nested lists}}``, human readable; non-finite floats are
    written as the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (strict JSON).

Header keys::

    format          "limb-artefact"
    format_version  1 (int)
    kind            e.g. "coefficient-table", "ankle-params"
    limb_version    limb.__version__ of the writer
    created_utc     ISO 8601, e.g. "2026-12-12T07:00:00Z"
    meta            the caller's dict (orders, units, band, hashes, build settings, errors, ...)
    arrays          {name: {"shape": [...], "dtype": "<f8"}}
    content_sha256  SHA-256 (hex) of  canonical_json(header without content_sha256)
                                      || bytes(array_1) || ... || bytes(array_k)

with the arrays taken in sorted name order and their bytes in C order. ``canonical_json`` is
:func:`canonical_json` (sorted keys, no spaces, UTF-8, no NaN). The hash is the same for both
containers, so a file converted from one to the other keeps its hash.

:func:`load_artefact` checks, in this order: the file exists (``missing``), can be read to the
end (``truncated``), parses, carries the limb-artefact format (``mismatch``), has the supported
``format_version`` (``version``), has a matching hash and array shapes (``corrupted``), has the
requested ``kind`` (``mismatch``), and that each ``expect`` entry equals ``meta`` (``stale``).
Every :class:`~limb.errors.ArtefactError` message ends with the caller's rebuild hint.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from limb import __version__ as _LIMB_VERSION
from limb.errors import ArtefactError, InputError
from limb.io.atomic import atomic_open

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Artefact",
    "canonical_hash",
    "canonical_json",
    "check_artefact_path",
    "file_sha256",
    "load_artefact",
    "save_artefact",
]

FORMAT: Final[str] = "limb-artefact"
FORMAT_VERSION: Final[int] = 1
_HEADER_MEMBER: Final[str] = "__header__"
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]*$")
_DTYPE_KINDS = "biuf"  # bool, signed, unsigned, float
_HEADER_KEYS = (
    "format",
    "format_version",
    "kind",
    "limb_version",
    "created_utc",
    "meta",
    "arrays",
    "content_sha256",
)


# --------------------------------------------------------------------------------------------
# hashing helpers


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in _DTYPE_KINDS:
            raise InputError(f"array of dtype {obj.dtype} is not JSON data (numeric and "
                             "boolean arrays are)")
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        raise InputError("a set has no canonical order; pass a sorted list")
    raise InputError(f"object of type {type(obj).__name__} is not JSON data (dict, list, "
                     "str, int, float, bool, None, numpy scalars and arrays are)")


def canonical_json(obj: object) -> bytes:
    """The canonical JSON encoding of ``obj`` (UTF-8 bytes): keys sorted, separators ``,`` and
    ``:`` without spaces, non-ASCII kept, NaN/infinity refused. Tuples become lists, numpy
    scalars and numeric arrays their Python values.

    Raises :class:`InputError` if ``obj`` is not JSON data.
    """
    try:
        text = json.dumps(
            obj,
            sort_keys=True,
            separators=(",", ":"),
            ensure_ascii=False,
            allow_nan=False,
            default=_json_default,
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"value is not canonical JSON data: {exc}") from None
    return text.encode("utf-8")


def canonical_hash(obj: object) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``obj``: a hash of a muscle set, a parameter
    dict, ... that does not depend on key order or whitespace."""
    return hashlib.sha256(canonical_json(obj)).hexdigest()


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes (e.g. a URDF), read in 1 MiB blocks."""
    p = Path(path)
    h = hashlib.sha256()
    try:
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except FileNotFoundError:
        raise InputError(f"file_sha256: file '{p}' does not exist") from None
    return h.hexdigest()


def _content_hash(header_wo_hash: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256(canonical_json(header_wo_hash))
    for name in sorted(arrays):
        h.update(np.asarray(arrays[name]).tobytes(order="C"))
    return h.hexdigest()


def _normalise(value: object) -> object:
    """``value`` as it comes back from a JSON round trip (tuples -> lists, numpy -> Python)."""
    return json.loads(canonical_json(value))


# --------------------------------------------------------------------------------------------
# the value


@dataclass(frozen=True, eq=False)
class Artefact:
    """A loaded artefact: the full ``header``, its ``meta`` and the read-only ``arrays``."""

    header: dict[str, Any]
    meta: dict[str, Any]
    arrays: dict[str, NDArray[Any]]

    @property
    def kind(self) -> str:
        """The artefact kind, e.g. ``"coefficient-table"``."""
        return str(self.header["kind"])

    @property
    def content_sha256(self) -> str:
        """The content hash recorded in (and verified against) the file."""
        return str(self.header["content_sha256"])


# --------------------------------------------------------------------------------------------
# saving


def _container(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in (".npz", ".json"):
        raise InputError(
            f"artefact file '{path}' has extension '{ext}'; supported extensions are: .npz, .json"
        )
    return ext


def check_artefact_path(path: str | os.PathLike[str]) -> None:
    """Refuse an artefact path :func:`save_artefact` would refuse, before any long work.

    Parameters
    ----------
    path : the file to write.

    Raises
    ------
    InputError : an extension other than ``.npz`` or ``.json``.
    """
    _container(Path(path))


def _check_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise InputError(
                f"artefact array name {name!r} must match [A-Za-z][A-Za-z0-9_.-]* "
                "(names starting with '_' are reserved)"
            )
        a = np.asarray(value)
        if a.dtype.kind not in _DTYPE_KINDS:
            raise InputError(
                f"artefact array '{name}' has dtype {a.dtype}; allowed are bool, integer, "
                "unsigned and float dtypes"
            )
        out[name] = a if a.flags.c_contiguous else a.copy(order="C")
    return out


def _json_array(a: NDArray[Any]) -> object:
    def fix(x: object) -> object:
        if isinstance(x, list):
            return [fix(v) for v in x]
        if isinstance(x, float) and not math.isfinite(x):
            return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")
        return x

    return fix(a.tolist())


def _pretty(obj: object, indent: int = 0) -> str:
    """JSON with one key per line; lists without nested containers kept on one line."""
    pad = " " * (indent + 1)
    if isinstance(obj, dict) and obj:
        items = [
            f"{pad}{json.dumps(k, ensure_ascii=False)}: {_pretty(v, indent + 1)}"
            for k, v in sorted(obj.items())
        ]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    if isinstance(obj, list) and any(isinstance(v, dict | list) for v in obj):
        items = [pad + _pretty(v, indent + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"
    return json.dumps(obj, ensure_ascii=False, separators=(", ", ": "))


def _dump_json_container(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> str:
    parts = ['{\n"header": ', _pretty(header)]
    parts.append(',\n"arrays": {')
    names = sorted(arrays)
    for i, name in enumerate(names):
        a = arrays[name]
        value = _json_array(a)
        parts.append("\n" if i == 0 else ",\n")
        parts.append(json.dumps(name) + ": ")
        if a.ndim >= 2 and isinstance(value, list) and value:
            rows = [json.dumps(r, separators=(",", ":")) for r in value]
            parts.append("[\n  " + ",\n  ".join(rows) + "\n ]")
        else:
            parts.append(json.dumps(value, separators=(",", ":")))
    parts.append("\n}\n}\n")
    return "".join(parts)


def save_artefact(
    path: str | os.PathLike[str],
    kind: str,
    meta: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
) -> str:
    """Write an artefact atomically; the container follows the extension (``.npz``/``.json``).

    ``meta`` must be JSON data (numpy scalars/arrays are converted, NaN refused); ``arrays``
    maps names (``[A-Za-z][A-Za-z0-9_.-]*``) to bool/int/uint/float arrays. Returns the
    ``content_sha256`` written in the header.
    """
    p = Path(path)
    ext = _container(p)
    if not isinstance(kind, str) or not kind.strip():
        raise InputError(f"artefact kind {kind!r} must be a non-empty string")
    if not isinstance(meta, Mapping):
        raise InputError(f"artefact meta must be a mapping, got {type(meta).__name__}")
    arrs = _check_arrays(arrays)
    meta_json = _normalise(dict(meta))
    header: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "limb_version": _LIMB_VERSION,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "meta": meta_json,
        "arrays": {
            name: {"shape": list(a.shape), "dtype": a.dtype.str} for name, a in arrs.items()
        },
    }
    digest = _content_hash(header, arrs)
    header["content_sha256"] = digest
    if ext == ".npz":
        header_bytes = np.frombuffer(
            json.dumps(header, sort_keys=True, ensure_ascii=False).encode("utf-8"), dtype=np.uint8
        )
        with atomic_open(p, "wb") as fh:
            with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED) as zf:
                for name, a in [(_HEADER_MEMBER, header_bytes), *sorted(arrs.items())]:
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, a, allow_pickle=False)
                    zf.writestr(name + ".npy", buf.getvalue())
    else:
        with atomic_open(p, "w") as ft:
            ft.write(_dump_json_container(header, arrs))
    return digest


# --------------------------------------------------------------------------------------------
# loading


class _Fail(ArtefactError):
    """Inside :func:`load_artefact`: why the file cannot be used; re-raised with its path."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail, reason)
        self.detail = detail


def _read_npz(raw: bytes) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    try:
        zf = zipfile.ZipFile(io.BytesIO(raw))
    except zipfile.BadZipFile:
        if raw.startswith(b"PK\x03\x04") and b"PK\x05\x06" not in raw[-(65536 + 22) :]:
            raise _Fail(
                "truncated", f"the zip archive ends after {len(raw)} bytes, before its directory"
            ) from None
        raise _Fail("corrupted", "not a readable zip archive") from None
    members: dict[str, NDArray[Any]] = {}
    with zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                raise _Fail("corrupted", f"unexpected member '{info.filename}'")
            try:
                data = zf.read(info)
                a = np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
            except zipfile.BadZipFile as exc:
                raise _Fail("corrupted", f"member '{info.filename}': {exc}") from None
            except (ValueError, OSError, EOFError) as exc:
                raise _Fail("corrupted", f"member '{info.filename}' unreadable: {exc}") from None
            members[info.filename[: -len(".npy")]] = a
    if _HEADER_MEMBER not in members:
        raise _Fail("corrupted", f"no '{_HEADER_MEMBER}' member")
    hb = members.pop(_HEADER_MEMBER)
    if hb.dtype != np.uint8 or hb.ndim != 1:
        raise _Fail("corrupted", f"'{_HEADER_MEMBER}' is not a 1-D uint8 array")
    try:
        header = json.loads(hb.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _Fail("corrupted", f"header is not valid JSON: {exc}") from None
    if not isinstance(header, dict):
        raise _Fail("corrupted", "header is not a JSON object")
    return header, members


def _flatten(x: object, out: list[object]) -> None:
    if isinstance(x, list):
        for v in x:
            _flatten(v, out)
    else:
        out.append(x)


_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _array_from_json(name: str, value: object, shape: list[int], dtype: np.dtype) -> NDArray[Any]:
    flat: list[object] = []
    _flatten(value, flat)
    n = int(np.prod(shape)) if shape else 1
    if len(flat) != n:
        raise _Fail(
            "corrupted", f"array '{name}' has {len(flat)} values, its shape {shape} needs {n}"
        )
    vals: list[object] = []
    for v in flat:
        if isinstance(v, str):
            if v not in _NONFINITE or dtype.kind != "f":
                raise _Fail("corrupted", f"array '{name}' holds the string {v!r}")
            vals.append(_NONFINITE[v])
        elif isinstance(v, bool | int | float):
            vals.append(v)
        else:
            raise _Fail("corrupted", f"array '{name}' holds a non-number {v!r}")
    try:
        a = np.array(vals, dtype=dtype).reshape(shape)
    except (ValueError, OverflowError, TypeError) as exc:
        raise _Fail("corrupted", f"array '{name}': {exc}") from None
    return a


def _read_json(raw: bytes) -> tuple[dict[str, Any], dict[str, Any]]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _Fail("corrupted", f"not UTF-8 text: {exc}") from None
    if not text.rstrip().endswith("}"):
        raise _Fail("truncated", f"the JSON text ends after {len(raw)} bytes, unclosed")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _Fail("corrupted", f"not valid JSON: {exc}") from None
    if isinstance(doc, dict) and isinstance(doc.get("format"), str) and "header" not in doc:
        raise _Fail("mismatch", f"is a {doc['format']!r} file, not a limb artefact")
    if not isinstance(doc, dict) or not isinstance(doc.get("header"), dict):
        raise _Fail("corrupted", "no 'header' object")
    if not isinstance(doc.get("arrays"), dict):
        raise _Fail("corrupted", "no 'arrays' object")
    return doc["header"], doc["arrays"]


def _suffix(hint: str) -> str:
    return f"; {hint}" if hint else ""


def _fmt_value(v: object) -> str:
    if v is _ABSENT:
        return "absent"
    return json.dumps(v, ensure_ascii=False, sort_keys=True)


_ABSENT = object()


def load_artefact(
    path: str | os.PathLike[str],
    kind: str | None,
    *,
    expect: Mapping[str, object] | None = None,
    rebuild_hint: str = "",
) -> Artefact:
    """Load and verify an artefact of ``kind`` (``None``: of any kind; the caller reads
    :attr:`Artefact.kind`, e.g. to accept one of several kinds from one read of the file).

    ``expect`` maps ``meta`` keys to the values the caller needs (compared after a JSON round
    trip, so tuples equal lists; floats compare exactly). Raises
    :class:`~limb.errors.ArtefactError` with ``reason`` in ``missing``, ``truncated``,
    ``corrupted``, ``version``, ``mismatch``, ``stale``; each message starts with
    ``"<kind> artefact '<path>' "`` (``kind=None``: ``"artefact '<path>' "``) and ends with
    ``rebuild_hint`` (after ``"; "``).
    """
    p = Path(path)
    ext = _container(p)
    where = f"{kind} artefact '{p}'" if kind is not None else f"artefact '{p}'"
    hint = _suffix(rebuild_hint)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ArtefactError(f"{where} is missing{hint}", "missing") from None
    except OSError as exc:
        raise ArtefactError(f"{where} is unreadable ({exc.strerror}){hint}", "corrupted") from None
    try:
        if not raw:
            raise _Fail("truncated", "the file is empty")
        if ext == ".npz":
            header, arrays = _read_npz(raw)
            json_arrays: dict[str, Any] | None = None
        else:
            header, json_arrays = _read_json(raw)
            arrays = {}
        fmt = header.get("format")
        if fmt != FORMAT:
            raise _Fail("mismatch", f"is not a limb artefact (format {_fmt_value(fmt)})")
        version = header.get("format_version")
        if not isinstance(version, int) or isinstance(version, bool):
            raise _Fail("corrupted", f"format_version {_fmt_value(version)} is not an integer")
        if version != FORMAT_VERSION:
            rel = "newer" if version > FORMAT_VERSION else "older"
            todo = "upgrade limb or rebuild it" if rel == "newer" else "rebuild it"
            raise _Fail(
                "version",
                f"has format_version {version}, {rel} than the version this limb "
                f"({_LIMB_VERSION}) reads ({FORMAT_VERSION}); {todo}",
            )
        missing_keys = [k for k in _HEADER_KEYS if k not in header]
        if missing_keys:
            raise _Fail("corrupted", f"header lacks {', '.join(missing_keys)}")
        spec = header["arrays"]
        if not isinstance(spec, dict) or not isinstance(header["meta"], dict):
            raise _Fail("corrupted", "header 'arrays' or 'meta' is not an object")
        names = set(json_arrays) if json_arrays is not None else set(arrays)
        if names != set(spec):
            raise _Fail(
                "corrupted",
                f"arrays {sorted(names)} differ from the header's list {sorted(spec)}",
            )
        for name, s in spec.items():
            try:
                shape = [int(v) for v in s["shape"]]
                dtype = np.dtype(s["dtype"])
            except (KeyError, TypeError, ValueError):
                raise _Fail("corrupted", f"header entry of array '{name}' is malformed") from None
            if dtype.kind not in _DTYPE_KINDS:
                raise _Fail("corrupted", f"array '{name}' has dtype {dtype}")
            if json_arrays is not None:
                arrays[name] = _array_from_json(name, json_arrays[name], shape, dtype)
            a = arrays[name]
            if list(a.shape) != shape or a.dtype != dtype:
                raise _Fail(
                    "corrupted",
                    f"array '{name}' is {a.dtype.str}{list(a.shape)}, the header says "
                    f"{dtype.str}{shape}",
                )
        recorded = header["content_sha256"]
        body = {k: v for k, v in header.items() if k != "content_sha256"}
        try:
            actual = _content_hash(body, arrays)
        except InputError:
            raise _Fail("corrupted", "header holds non-JSON values") from None
        if actual != recorded:
            raise _Fail("corrupted", f"content hash {actual[:12]}... differs from the recorded one")
    except _Fail as f:
        if f.reason == "mismatch":
            raise ArtefactError(f"{where} {f.detail}{hint}", "mismatch") from None
        if f.reason == "version":
            raise ArtefactError(f"{where} {f.detail}{hint}", "version") from None
        raise ArtefactError(f"{where} is {f.reason} ({f.detail}){hint}", f.reason) from None

    if kind is not None and header["kind"] != kind:
        raise ArtefactError(
            f"{where} holds a {_fmt_value(header['kind'])} artefact, not {_fmt_value(kind)}{hint}",
            "mismatch",
        )
    meta: dict[str, Any] = header["meta"]
    if expect:
        stale = []
        for key, wanted in expect.items():
            have = meta.get(key, _ABSENT)
            want = _normalise(wanted)
            if have is _ABSENT or have != want:
                stale.append(
                    f"meta['{key}'] is {_fmt_value(have)} in the file, expected {_fmt_value(want)}"
                )
        if stale:
            raise ArtefactError(f"{where} is stale: {'; '.join(stale)}{hint}", "stale")
    for a in arrays.values():
        a.setflags(write=False)
    return Artefact(header=header, meta=meta, arrays=arrays)
