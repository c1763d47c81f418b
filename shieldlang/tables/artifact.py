"""The compiled artifact: `CompiledTables` as one `.npz` file (docs/compiling.md, "The artifact").

The tables: arrays `safe, winning, preferred, preference_rule, violation, violation_state,
terminal`, the witness arrays `forced_in, witness_action, witness_next` (absent in artifacts
written before them: those still load, and explain without a witness), for a spec with history
the product map (`PRODUCT_ARRAYS`, `product_*`, and meta `monitor_names`; the tables are then
over product states), and the JSON `meta` (`Meta`). Nothing is pickled: the file loads with
`numpy.load(path, allow_pickle=False)`.

Formats:
- `shieldlang/1` and `shieldlang/2` (read): every table as it is, the meta a 0-d unicode
  string; `/2` added the product map. They load exactly as they did.
- `shieldlang/3` (written): the same tables compactly encoded (`encode_members`: packed bits,
  the -1 entries of mostly -1 tables left out, narrow integers, deltas, `product_index` rebuilt
  on load), the meta UTF-8 bytes with the `sizes` the shapes are written in, and the checksum
  over the encoded members: at 1000 x 1000 a tenth of the bytes to hash and deflate.
A product map that does not fit its tables (a pair mapped twice, a monitor update out of
range) is a `DataError`, never a shield that tracks the wrong monitor state.

What the checks protect (docs/compiling.md says the same to users):
- `meta["tables_sha256"]`, a plain SHA-256 over every array (`shieldlang/3`: every stored
  member) and the rest of the meta, catches
  damage and careless edits; anyone can recompute it, so it proves nothing about who wrote
  the file.
- `meta["tables_hmac"]`, an HMAC-SHA256 with a secret key (`compile --key-file`,
  `SHIELDLANG_KEY`), proves the file was written by someone holding the key.
- `Shield.load(path, spec=spec)` compiles the spec again and refuses tables that differ.

The reader never trusts a size it has not checked: every zip member's declared size is
weighed against a budget, and every array header against its member, before a byte is read,
and (`shieldlang/3`) what the tables take decoded before decoding, so a zip bomb or a lying
header is a `DataError`, not an out-of-memory kill.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import os
import signal
import stat
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.tables.compiled import CHECKSUM_KEY, FORMAT, HMAC_KEY, LEAVES_WINNING, READ_FORMATS, CompiledTables, Meta, WorldMeta
from shieldlang.tables.product_map import ProductMap

__all__ = [
    "ARRAYS",
    "WITNESS_ARRAYS",
    "PRODUCT_ARRAYS",
    "check_product",
    "CHECKSUM_KEY",
    "HMAC_KEY",
    "KEY_ENV",
    "MAX_ARTIFACT_BYTES",
    "check_matches",
    "compare_tables",
    "load_tables",
    "read_key_file",
    "save_tables",
    "spec_blocks",
    "tables_checksum",
    "SIZES_KEY",
    "decode_members",
    "encode_members",
    "member_names",
    "members_checksum",
]

#: Array name -> (dtype, shape in terms of S and A).
ARRAYS: Mapping[str, tuple[np.dtype[Any], str]] = {
    "safe": (np.dtype(bool), "SA"),
    "winning": (np.dtype(bool), "S"),
    "preferred": (np.dtype(np.int16), "S"),
    "preference_rule": (np.dtype(np.int16), "S"),
    "violation": (np.dtype(np.int16), "SA"),
    "violation_state": (np.dtype(np.int32), "SA"),
    "terminal": (np.dtype(bool), "S"),
}

#: Arrays an artifact may lack (written before explanations had witnesses): all or none.
WITNESS_ARRAYS: Mapping[str, tuple[np.dtype[Any], str]] = {
    "forced_in": (np.dtype(np.int32), "S"),
    "witness_action": (np.dtype(np.int16), "S"),
    "witness_next": (np.dtype(np.int32), "S"),
}

#: The product map of a spec with history (format `shieldlang/2`): all or none. Shapes in terms
#: of S (the tables' states, here product states), A, W (world states), M (monitor states) and
#: L (letters). The attribute of `ProductMap` each holds is the name without `product_`.
PRODUCT_ARRAYS: Mapping[str, tuple[np.dtype[Any], str]] = {
    "product_world_state": (np.dtype(np.int32), "S"),
    "product_monitor_state": (np.dtype(np.int32), "S"),
    "product_letter": (np.dtype(np.int32), "W"),
    "product_update": (np.dtype(np.int32), "MLA"),
    "product_initial": (np.dtype(np.int32), "L"),
    "product_index": (np.dtype(np.int32), "WM"),
    "product_violated": (np.dtype(np.int16), "M"),
}

#: The meta key holding the product's monitor state names (moved into `ProductMap` on load).
MONITOR_NAMES_KEY = "monitor_names"

#: `shieldlang/3`: the meta key holding the sizes the arrays' shapes are written in (S, A, and
#: for a product W, M, L); moved out of the meta on load, like `monitor_names`.
SIZES_KEY = "sizes"

#: `shieldlang/3` encodings, fixed by array name (never read from the file). Every member is a
#: 1-d `.npy` array of the C-order flattened table:
#: - BITS: a boolean table as `np.packbits` bytes;
#: - SPARSE: a table that is mostly -1 as `NAME.mask` (packed bits: the entry is not -1) and
#:   `NAME.values` (the other entries, in order); for RELATIVE tables (they hold state numbers)
#:   each value is stored as its offset from the entry's own state (a neighbour is a small number).
#:   Where MASK_OF names another table, the mask (and `terminal`'s bits) is stored XORed with
#:   that table's packed bits (its BITS, or its own mask): they nearly always agree (a pair is
#:   unsafe exactly where it violates something, a terminal state is an obstacle or a goal
#:   outside the winning region), so what is stored is runs of one byte, which deflate about 20
#:   times faster;
#: - DELTA: the differences of consecutive entries (the first against 0);
#: - DERIVED: not stored, rebuilt on load (`product_index` is the inverse of
#:   `product_world_state` and `product_monitor_state`);
#: - every other table: its entries.
#: Integers are stored in the smallest signed dtype that holds them (int8 ... int64) and widened
#: back to the table's own dtype on load.
BITS = frozenset({"safe", "winning", "terminal"})
SPARSE = frozenset({"preferred", "preference_rule", "violation", "violation_state", "forced_in", "witness_action", "witness_next"})
RELATIVE = frozenset({"violation_state", "witness_next"})
DELTA = frozenset({"product_world_state"})
DERIVED = frozenset({"product_index"})
MASK_OF: Mapping[str, str] = {
    "terminal": "winning",
    "violation": "safe",
    "violation_state": "violation",
    "preference_rule": "preferred",
    "forced_in": "winning",
    "witness_next": "witness_action",
}

#: Bytes of each of the three samples `_worth_deflating` compresses to decide.
_SAMPLE = 1 << 14

#: The environment variable holding the key of signed artifacts.
KEY_ENV = "SHIELDLANG_KEY"

#: Largest artifact read, uncompressed (every member's declared size together): a
#: 3000 x 3000 grid's tables are about 330 MB.
MAX_ARTIFACT_BYTES = 1 << 30

#: The spec blocks the tables depend on, in the order messages name them.
BLOCKS: tuple[str, ...] = ("world", "safety", "preferences", "explanations")

_RECOMPILE = "compile the spec again: shieldlang compile SPEC -o ARTIFACT"
_HEADER_LIMIT = 1 << 16


# ---------------------------------------------------------------- hashing


def _digest_input(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> Iterator[bytes]:
    """The bytes the checksum and the HMAC cover: every array (fixed order, with dtype and
    shape) and the meta without the checksum and the HMAC. The witness and product arrays count
    when present, so an artifact written before them keeps its checksum."""
    for name in (*ARRAYS, *(n for n in WITNESS_ARRAYS if n in arrays), *(n for n in PRODUCT_ARRAYS if n in arrays)):
        array = np.ascontiguousarray(arrays[name])
        yield f"{name}:{array.dtype.str}:{array.shape}\n".encode()
        yield array.tobytes()
    rest = {k: v for k, v in meta.items() if k not in (CHECKSUM_KEY, HMAC_KEY)}
    yield json.dumps(rest, sort_keys=True, ensure_ascii=False).encode("utf-8", "surrogatepass")


def tables_checksum(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    """SHA-256 of the arrays and the meta (without the checksum and HMAC themselves)."""
    return _hexdigest(hashlib.sha256(), _digest_input(arrays, meta))


def _tables_hmac(key: bytes, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    return _hexdigest(hmac.new(key, digestmod=hashlib.sha256), _digest_input(arrays, meta))


def _member_digest_input(members: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> Iterator[bytes | memoryview]:
    """`shieldlang/3`: what the checksum and the HMAC cover: every encoded member but the meta
    (sorted by name, with dtype and shape) and the meta without the checksum and the HMAC. The
    encoded bytes are a fraction of the tables', so hashing them is that much cheaper; the
    meta's `sizes` and the fixed encodings make them stand for exactly one set of tables."""
    for name in sorted(n for n in members if n != "meta"):
        array = np.ascontiguousarray(members[name])
        yield f"{name}:{array.dtype.str}:{array.shape}\n".encode()
        yield array.data.cast("B") if array.size else b""  # the bytes themselves, not a copy
    rest = {k: v for k, v in meta.items() if k not in (CHECKSUM_KEY, HMAC_KEY)}
    yield json.dumps(rest, sort_keys=True, ensure_ascii=False).encode("utf-8", "surrogatepass")


def members_checksum(members: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    """SHA-256 of a `shieldlang/3` artifact's encoded members and meta (without the checksum and
    HMAC themselves): what its meta `tables_sha256` holds."""
    return _hexdigest(hashlib.sha256(), _member_digest_input(members, meta))


def _members_hmac(key: bytes, members: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    return _hexdigest(hmac.new(key, digestmod=hashlib.sha256), _member_digest_input(members, meta))


def _hexdigest(hasher: Any, chunks: Iterable[bytes | memoryview]) -> str:
    """`hasher` (a hashlib or hmac object) fed every chunk, as hex."""
    for chunk in chunks:
        hasher.update(chunk)
    return str(hasher.hexdigest())


def _key_bytes(key: bytes | str | None, *, from_env: bool = True) -> bytes | None:
    """The key in effect: `key`, else `SHIELDLANG_KEY` (when `from_env`), else None."""
    if key is None and from_env:
        key = os.environ.get(KEY_ENV) or None
    if key is None:
        return None
    if isinstance(key, str):
        key = key.encode("utf-8", "surrogateescape")
    if not isinstance(key, bytes):
        raise DataError(f"a key is bytes or a string, not {type(key).__name__}")
    if not key:
        raise DataError("the key is empty", f"give a secret of at least 16 bytes (--key-file FILE or {KEY_ENV})")
    return key


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The key in a file (surrounding whitespace ignored): what `compile --key-file` reads."""
    where = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            key = handle.read(1 << 16).strip()
    except OSError as error:
        raise DataError(f"cannot read the key file: {error.strerror or error}", None, where) from None
    if not key:
        raise DataError("the key file is empty", "put a secret of at least 16 bytes in it, e.g. `head -c 32 /dev/urandom | base64`", where)
    return key


def spec_blocks(spec: Any) -> dict[str, str]:
    """Per block, a SHA-256 of what the tables depend on in it: the world's cells and labels
    (not its rewards: only the environment uses them), the safety rules and lookahead, the
    preference rules, the explanation templates. Comments and layout are in none of them."""
    from shieldlang.lang.printer import format_gym_item, format_preference_rule, format_safety_rule
    from shieldlang.lang.spec import GridLayout
    from shieldlang.lang.syntax import GridWorld, RegionAlgebra, RegionCells, RegionRect

    world = hashlib.sha256()
    if isinstance(spec.world, GridLayout):
        layout = spec.world
        world.update(f"grid {layout.rows} {layout.cols} start {tuple(layout.start)}\n".encode())
        for name, mask in (("obstacles", layout.obstacles), ("goals", layout.goals), *sorted(layout.labels.items())):
            world.update(f"{name}:".encode("utf-8", "surrogatepass") + np.packbits(np.asarray(mask, dtype=bool)).tobytes() + b"\n")
        tree_world = spec.tree.world
        if isinstance(tree_world, GridWorld):
            regions = sorted(item.name for item in tree_world.items if isinstance(item, (RegionRect, RegionCells, RegionAlgebra)))
            world.update(("regions " + " ".join(regions)).encode("utf-8", "surrogatepass"))
    elif type(spec.world).__name__ == "PrismWorld":
        from shieldlang.worlds.prism import fingerprint

        world.update(fingerprint(spec).encode("utf-8", "surrogatepass"))
    else:
        world.update(f"gym {spec.world.env_id}\n".encode("utf-8", "surrogatepass"))
        for item in spec.world.items:
            world.update((format_gym_item(item) + "\n").encode("utf-8", "surrogatepass"))

    def text_digest(lines: Any) -> str:
        return hashlib.sha256("\n".join(lines).encode("utf-8", "surrogatepass")).hexdigest()

    templates = {getattr(kind, "value", str(kind)): text for kind, text in spec.templates.items()}
    return {
        "world": world.hexdigest(),
        "safety": text_digest([f"lookahead {spec.lookahead}", *(format_safety_rule(r) for r in spec.safety_rules)]),
        "preferences": text_digest(format_preference_rule(r) for r in spec.preference_rules),
        "explanations": text_digest(json.dumps(templates, sort_keys=True, ensure_ascii=False).splitlines()),
    }


# ---------------------------------------------------------------- writing


def save_tables(tables: CompiledTables, path: str | os.PathLike[str], *, key: bytes | str | None = None) -> None:
    """Write `tables` to `path`: a compressed npz, written to a temporary file in the same
    folder and renamed over the target, so a crash never leaves half an artifact. With `key`,
    the artifact is signed (meta `tables_hmac`). Refuses targets that are not plain files
    (folders, devices, FIFOs, symbolic links) and read-only files."""
    target = check_output_path(path)
    signing_key = _key_bytes(key, from_env=False)
    arrays: dict[str, np.ndarray] = {}
    for name, (dtype, _) in ARRAYS.items():
        arrays[name] = np.ascontiguousarray(np.asarray(getattr(tables, name)).astype(dtype, copy=False))
    if tables.has_witnesses:
        for name, (dtype, _) in WITNESS_ARRAYS.items():
            arrays[name] = np.ascontiguousarray(np.asarray(getattr(tables, name)).astype(dtype, copy=False))
    meta = tables.meta.to_json()
    meta.pop(CHECKSUM_KEY, None)
    meta.pop(HMAC_KEY, None)
    meta["format"] = FORMAT
    meta.pop(MONITOR_NAMES_KEY, None)
    product = tables.product
    if product is not None:
        check_product(product, tables.n_states, tables.n_actions, len(tables.meta.safety_rules), os.fspath(path))
        for name, (dtype, _) in PRODUCT_ARRAYS.items():
            arrays[name] = np.ascontiguousarray(np.asarray(getattr(product, name.removeprefix("product_"))).astype(dtype, copy=False))
        meta[MONITOR_NAMES_KEY] = list(product.monitor_names)
    meta[SIZES_KEY] = _sizes_of(arrays)
    members = encode_members(arrays)
    where = os.fspath(path)
    try:
        meta[CHECKSUM_KEY] = members_checksum(members, meta)
        if signing_key is not None:
            meta[HMAC_KEY] = _members_hmac(signing_key, members, meta)
        text = json.dumps(meta, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise DataError(f"the tables' meta cannot be stored as JSON: {error}", where=where) from None
    directory = target.parent
    try:
        handle, temporary = tempfile.mkstemp(prefix=".shieldlang-", suffix=".npz", dir=directory)
    except FileNotFoundError:
        raise DataError("the folder to write the artifact into does not exist", where=where) from None
    except PermissionError:
        raise DataError("permission denied: cannot write in this folder", where=where) from None
    except OSError as error:
        raise DataError(f"cannot write the artifact: {error.strerror or error}", where=where) from None
    try:
        with _terminate_raises(), os.fdopen(handle, "wb") as file:
            _write_npz(file, {"meta": np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8), **members})
            file.flush()
            os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes it private; give it the usual mode
            os.replace(temporary, target)
    except OSError as error:
        raise DataError(f"cannot write the artifact: {error.strerror or error}", where=where) from None
    finally:
        # Every way out (an error, Ctrl-C, SIGTERM) removes the temporary file; after the
        # rename it no longer exists.
        with contextlib.suppress(OSError):
            os.unlink(temporary)


def check_output_path(path: str | os.PathLike[str]) -> Path:
    """The target of `save_tables`, refused with a message when it is not a plain writable
    file (or a new name in an existing folder). Commands call it before compiling."""
    where = os.fspath(path)
    if not where:
        raise DataError("no file name given", "give a file name ending in .npz")
    target = Path(where)
    try:
        info = os.lstat(target)
    except FileNotFoundError:
        info = None
    except OSError as error:
        raise DataError(f"cannot write the artifact: {error.strerror or error}", where=where) from None
    if info is not None:
        if stat.S_ISLNK(info.st_mode):
            raise DataError(
                f"this is a symbolic link (to {os.readlink(target)}); shieldlang does not write through links",
                "give the real path of the file to write",
                where,
            )
        if stat.S_ISDIR(info.st_mode):
            raise DataError("this is a folder", f"give a file name in it, e.g. {os.path.join(where, 'shield.npz')}", where)
        if not stat.S_ISREG(info.st_mode):
            raise DataError(
                f"this is {_file_kind(info.st_mode)}, not a regular file; an artifact is only written to a file",
                "give a file name ending in .npz",
                where,
            )
        if not info.st_mode & 0o222 or not os.access(target, os.W_OK):  # the mode bits too: root may write anything
            raise DataError("this file is read-only: not replacing it", "choose another name, or make it writable first", where)
    parent = target.parent
    if not parent.is_dir():
        raise DataError("the folder to write the artifact into does not exist", where=where)
    return target


def _file_kind(mode: int) -> str:
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a special file"


@contextlib.contextmanager
def _terminate_raises() -> Iterator[None]:
    """While writing, SIGTERM (and SIGHUP) raise SystemExit, so the temporary file is removed
    on the way out; outside the main thread, or with a handler already set, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None and signal.getsignal(sig) is signal.SIG_DFL:
            previous[sig] = signal.signal(sig, stop)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_npz(file: Any, arrays: Mapping[str, np.ndarray]) -> None:
    """What `np.savez_compressed` writes, at zlib level 1 (the members are long runs of the same
    few values: level 1 is about as small and several times faster), with members that deflate
    poorly stored as they are."""
    with zipfile.ZipFile(file, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, array in arrays.items():
            array = np.asanyarray(array)
            archive.compression = zipfile.ZIP_DEFLATED if _worth_deflating(array) else zipfile.ZIP_STORED
            with archive.open(name + ".npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)


def _worth_deflating(array: np.ndarray) -> bool:
    """Whether deflating `array` pays: not when three samples of it (start, middle, end) shrink
    by less than a fifth (packed bits of an irregular map: zlib would spend 20 ms a megabyte to
    save a tenth of it). Small members are deflated: their 128-byte `.npy` headers halve."""
    data = np.ascontiguousarray(array).reshape(-1).view(np.uint8)
    if data.size <= 3 * _SAMPLE:
        return True
    middle = data.size // 2
    sample = b"".join(data[i : i + _SAMPLE].tobytes() for i in (0, middle, data.size - _SAMPLE))
    return len(zlib.compress(sample, 1)) < 0.8 * len(sample)


def _sizes_of(arrays: Mapping[str, np.ndarray]) -> dict[str, int]:
    """The meta `sizes` of `shieldlang/3`: S and A, and for a product W, M and L."""
    n_states, n_actions = arrays["safe"].shape
    sizes = {"S": int(n_states), "A": int(n_actions)}
    if "product_update" in arrays:
        update = arrays["product_update"]
        sizes.update(W=int(arrays["product_letter"].shape[0]), M=int(update.shape[0]), L=int(update.shape[1]))
    return sizes


def _narrow(values: np.ndarray) -> np.ndarray:
    """`values` (integers) in the smallest signed dtype that holds every one of them."""
    if not values.size:
        return values.astype(np.int8)
    low, high = int(values.min()), int(values.max())
    for dtype in (np.int8, np.int16, np.int32):
        info = np.iinfo(dtype)
        if info.min <= low and high <= info.max:
            return values.astype(dtype, copy=False)
    return values.astype(np.int64, copy=False)


def _narrow_member(name: str, values: np.ndarray) -> dict[str, np.ndarray]:
    """The member `name` holding `values` narrowly: in the smallest dtype that holds them all,
    or, when that is smaller, in a smaller one with the few that do not fit as `NAME.at`
    (their positions) and `NAME.big` (their values), where the member itself holds 0. (A
    product's world states step by a row, about 1000, except at a few thousand level changes:
    int16 and a few exceptions take half the bytes of int32.)"""
    whole = _narrow(values)
    best, cost = None, whole.nbytes
    for dtype in (np.int8, np.int16):
        if np.dtype(dtype).itemsize >= whole.dtype.itemsize:
            break
        info = np.iinfo(dtype)
        fits = (values >= info.min) & (values <= info.max)
        price = values.size * np.dtype(dtype).itemsize + (values.size - int(np.count_nonzero(fits))) * 12
        if price < cost:
            best, cost = (dtype, fits), price
    if best is None:
        return {name: whole}
    dtype, fits = best
    outside = np.flatnonzero(~fits)
    stored = values.astype(dtype)  # wraps where it does not fit: those entries are set to 0
    stored[outside] = 0
    return {name: stored, name + ".at": _narrow(outside), name + ".big": _narrow(values[outside])}


def _with_exceptions(members: Mapping[str, np.ndarray], name: str, dtype: np.dtype[Any], where: str | None) -> np.ndarray:
    """The member `name` in `dtype`, its `NAME.at` entries set to `NAME.big` (when it has them)."""
    values = members[name]
    if name + ".at" not in members:
        return _fit(values, dtype, name, where)
    at, big = members[name + ".at"], members[name + ".big"]
    if at.shape != big.shape or (at.size and (int(at.min()) < 0 or int(at.max()) >= values.shape[0])):
        raise DataError(f"`{name}.at` and `{name}.big` do not fit `{name}`", _RECOMPILE, where)
    out = values.astype(dtype)
    out[at] = _fit(big, dtype, name, where)
    return out


def _xor(bits: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    """Packed `bits` XORed with the packed bits of the table MASK_OF names (its own inverse);
    as they are when there is none, or it has another length (a tampered file: the length
    check that follows refuses it)."""
    if reference is None or reference.shape != bits.shape:
        return bits
    return bits ^ reference


def encode_members(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The `shieldlang/3` members (all 1-d) of the tables' arrays (in their `ARRAYS`,
    `WITNESS_ARRAYS`, `PRODUCT_ARRAYS` dtypes), encoded as `BITS`, `SPARSE`, `DELTA` and
    `DERIVED` say. `decode_members` is its inverse."""
    members: dict[str, np.ndarray] = {}
    packed: dict[str, np.ndarray] = {}  # each BITS table and each mask, packed (before any XOR)
    for name, array in arrays.items():
        flat = np.ascontiguousarray(array).reshape(-1)
        if name in DERIVED:
            continue
        if name in BITS:
            packed[name] = np.packbits(flat.view(np.uint8) if flat.dtype == bool else flat.astype(bool))
            members[name] = _xor(packed[name], packed.get(MASK_OF.get(name, "")))
        elif name in SPARSE:
            mask = flat != -1
            packed[name] = np.packbits(mask)
            at = np.flatnonzero(mask)
            del mask
            values = flat[at]
            if name in RELATIVE:  # in place: at 10M cells each temporary here is 30 MB
                values = values.astype(np.int64)
                if array.ndim == 2:
                    at //= array.shape[1]
                values -= at
            del at
            members[name + ".mask"] = _xor(packed[name], packed.get(MASK_OF.get(name, "")))
            members.update(_narrow_member(name + ".values", values))
        elif name in DELTA:
            members.update(_narrow_member(name, np.diff(flat.astype(np.int64), prepend=np.int64(0))))
        else:
            members.update(_narrow_member(name, flat))
    return members


def member_names(names: Iterator[str] | tuple[str, ...]) -> list[str]:
    """The `shieldlang/3` members that hold the arrays `names`."""
    out: list[str] = []
    for name in names:
        if name in DERIVED:
            continue
        out.extend((name + ".mask", name + ".values") if name in SPARSE else (name,))
    return out


# ---------------------------------------------------------------- reading


def load_tables(
    path: str | os.PathLike[str],
    spec: Any = None,
    *,
    key: bytes | str | None = None,
    max_bytes: int = MAX_ARTIFACT_BYTES,
) -> CompiledTables:
    """Read and validate an artifact. With `spec`, refuse one compiled for another world or
    from a spec whose rules have changed since (`Shield.load` also compiles the spec again and
    compares). With a key (`key`, else `SHIELDLANG_KEY`), refuse one that is not signed with it.
    """
    where = os.fspath(path)
    signing_key = _key_bytes(key)
    size = _check_input_file(where)
    if size > max_bytes:
        raise DataError(f"the file is {size:,} bytes, more than the {max_bytes:,} an artifact may have", None, where)
    with _open_zip(where) as archive:
        infos = _infos(archive, where)
        if "meta" in infos and _is_bytes_meta(archive, infos["meta"], where):
            raw, arrays = _read_encoded(archive, infos, where, max_bytes, signing_key)
        else:
            raw, arrays = _read_plain(archive, infos, where, max_bytes, signing_key)
    product = _product_of(arrays, raw, where)
    meta = Meta.from_json(raw, where, complete=True)
    n_states, n_actions = arrays["safe"].shape
    meta.check_sizes(n_states, n_actions, where, n_world_states=None if product is None else product.n_world_states)
    _check_values(arrays, meta, where)
    if product is not None:
        check_product(product, n_states, n_actions, len(meta.safety_rules), where)
    tables = CompiledTables(
        meta=meta,
        safe=arrays["safe"],
        winning=arrays["winning"],
        preferred=arrays["preferred"],
        preference_rule=arrays["preference_rule"],
        violation=arrays["violation"],
        violation_state=arrays["violation_state"],
        terminal=arrays["terminal"],
        forced_in=arrays.get("forced_in"),
        witness_action=arrays.get("witness_action"),
        witness_next=arrays.get("witness_next"),
        product=product,
    )
    if spec is not None:
        check_matches(tables, spec, where)
    return tables


def _check_digests(
    raw: Mapping[str, Any], where: str, signing_key: bytes | None, checksum: Callable[[], str], signed: Callable[[bytes], str]
) -> None:
    """The meta's checksum, and with a key its HMAC, against what the contents give."""
    expected = raw.get(CHECKSUM_KEY)
    if not isinstance(expected, str):
        raise DataError("the artifact has no checksum (meta `tables_sha256`)", _RECOMPILE, where)
    if checksum() != expected:
        raise DataError("the artifact's contents do not match its checksum: the file was damaged or edited", _RECOMPILE, where)
    if signing_key is not None:
        signature = raw.get(HMAC_KEY)
        if not isinstance(signature, str):
            raise DataError(
                "the artifact is not signed, and a key was given: refusing it",
                "sign it when compiling: shieldlang compile SPEC -o ARTIFACT --key-file KEY",
                where,
            )
        if not hmac.compare_digest(signature, signed(signing_key)):
            raise DataError(
                "the artifact's signature does not match the key: it was edited, or signed with another key",
                "compile and sign it again with the right key (--key-file KEY)",
                where,
            )


def _read_plain(
    archive: zipfile.ZipFile, infos: Mapping[str, zipfile.ZipInfo], where: str, max_bytes: int, signing_key: bytes | None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A `shieldlang/1` or `shieldlang/2` artifact: every array as it is, the meta a 0-d str."""
    infos = _members(infos, where, max_bytes)
    meta_array = _read_member(archive, infos["meta"], np.dtype("U"), 0, where)
    arrays = {name: _read_member(archive, infos[name], dtype, len(dims), where) for name, (dtype, dims) in ARRAYS.items()}
    for name, (dtype, dims) in (*WITNESS_ARRAYS.items(), *PRODUCT_ARRAYS.items()):
        if name in infos:
            arrays[name] = _read_member(archive, infos[name], dtype, len(dims), where)
    raw = _parse_meta(meta_array, where)
    if raw.get("format") not in ("shieldlang/1", "shieldlang/2"):
        raise DataError(f"a `{raw.get('format')}` artifact stores its meta as UTF-8 bytes, not as this string", _RECOMPILE, where)
    _check_shapes(arrays, where)
    _check_digests(raw, where, signing_key, lambda: tables_checksum(arrays, raw), lambda key: _tables_hmac(key, arrays, raw))
    return raw, arrays


_INTEGERS = (np.dtype(np.int8), np.dtype(np.int16), np.dtype(np.int32), np.dtype(np.int64))
_BYTES = np.dtype(np.uint8)


def _is_bytes_meta(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: str) -> bool:
    """Whether the meta member is `shieldlang/3`'s UTF-8 bytes (else the older 0-d string)."""
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            read = np.lib.format.read_array_header_2_0 if version == (2, 0) else np.lib.format.read_array_header_1_0
            _, _, found = read(member, max_header_size=_HEADER_LIMIT)
    except Exception:  # the plain reader reads it again and says what is wrong
        return False
    return bool(found == _BYTES)


def _read_encoded(
    archive: zipfile.ZipFile, infos: Mapping[str, zipfile.ZipInfo], where: str, max_bytes: int, signing_key: bytes | None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A `shieldlang/3` artifact: the members read (each within its declared size), the
    checksum and HMAC checked over them, then decoded within `max_bytes`."""
    infos = _members(infos, where, max_bytes, encoded=True)
    data = _read_member(archive, infos["meta"], _BYTES, 1, where)
    try:
        text = data.tobytes().decode("utf-8", "surrogatepass")
    except UnicodeDecodeError as error:
        raise DataError(f"the artifact's `meta` is not UTF-8 text: {_reason(error)}", _RECOMPILE, where) from None
    raw = _parse_meta(text, where)
    if raw.get("format") != "shieldlang/3":
        raise DataError(f"a `{raw.get('format')}` artifact stores its meta as a string, not as UTF-8 bytes", _RECOMPILE, where)
    members: dict[str, np.ndarray] = {}
    for name, info in infos.items():
        if name != "meta":
            members[name] = _read_member(archive, info, _BYTES if name in BITS or name.endswith(".mask") else _INTEGERS, 1, where)
    _check_digests(raw, where, signing_key, lambda: members_checksum(members, raw), lambda key: _members_hmac(key, members, raw))
    sizes = _check_sizes(raw.pop(SIZES_KEY, None), "product_update" in members, where)
    budget = _decoded_bytes(sizes, "witness_next.mask" in members, "product_update" in members)
    if budget > max_bytes:
        raise DataError(
            f"the artifact's tables take {budget:,} bytes decoded, more than the {max_bytes:,} allowed; refused before decoding",
            "if you trust this file and have the memory, pass a larger max_bytes to load_tables",
            where,
        )
    return raw, decode_members(members, sizes, where)


def _check_sizes(value: Any, product: bool, where: str) -> dict[str, int]:
    """The meta `sizes` of a `shieldlang/3` artifact: S and A at least 1, and W, M, L for a product."""
    keys = ("S", "A", "W", "M", "L") if product else ("S", "A")
    if not isinstance(value, dict) or sorted(value) != sorted(keys):
        raise DataError(f"meta `{SIZES_KEY}` must give exactly " + ", ".join(keys), _RECOMPILE, where)
    for key in keys:
        size = value[key]
        if not isinstance(size, int) or isinstance(size, bool) or not 1 <= size < 1 << 40:
            raise DataError(f"meta `{SIZES_KEY}.{key}` must be a whole number >= 1", _RECOMPILE, where)
    return {key: int(value[key]) for key in keys}


def _decoded_bytes(sizes: Mapping[str, int], witnesses: bool, product: bool) -> int:
    """What the tables of `sizes` take in memory, decoded: the budget `max_bytes` bounds."""
    groups = [ARRAYS, *([WITNESS_ARRAYS] if witnesses else []), *([PRODUCT_ARRAYS] if product else [])]
    total = 0
    for group in groups:
        for dtype, dims in group.values():
            count = 1
            for dim in dims:
                count *= sizes[dim]
            total += count * dtype.itemsize
    return total


def _bits(members: Mapping[str, np.ndarray], name: str, count: int, where: str | None) -> np.ndarray:
    packed = members[name]
    if packed.shape[0] != (count + 7) // 8:
        raise DataError(f"`{name}` holds {packed.shape[0]:,} bytes; {count:,} bits take {(count + 7) // 8:,}", _RECOMPILE, where)
    return np.unpackbits(packed, count=count).view(bool)


def _fit(values: np.ndarray, dtype: np.dtype[Any], name: str, where: str | None) -> np.ndarray:
    """`values` in `dtype`, refused when one does not fit (it would wrap around)."""
    if values.dtype.itemsize > dtype.itemsize and values.size:
        info = np.iinfo(dtype)
        if int(values.min()) < info.min or int(values.max()) > info.max:
            raise DataError(f"`{name}` holds a value outside {dtype}", _RECOMPILE, where)
    return values.astype(dtype, copy=False)


def decode_members(members: Mapping[str, np.ndarray], sizes: Mapping[str, int], where: str | None = None) -> dict[str, np.ndarray]:
    """The tables' arrays (in their own dtypes and shapes) from `shieldlang/3` members and the
    meta `sizes`: the inverse of `encode_members`, with every length checked."""
    groups = [ARRAYS]
    if "witness_next.mask" in members:
        groups.append(WITNESS_ARRAYS)
    if "product_update" in members:
        groups.append(PRODUCT_ARRAYS)
    arrays: dict[str, np.ndarray] = {}
    packed: dict[str, np.ndarray] = {}  # each BITS table and each mask, packed (after the XOR)
    for group in groups:
        for name, (dtype, dims) in group.items():
            if name in DERIVED:
                continue
            shape = tuple(sizes[d] for d in dims)
            count = 1
            for side in shape:
                count *= side
            if name in BITS:
                packed[name] = _xor(members[name], packed.get(MASK_OF.get(name, "")))
                arrays[name] = _bits(packed, name, count, where).reshape(shape)
                continue
            if name in SPARSE:
                stored = packed[name] = _xor(members[name + ".mask"], packed.get(MASK_OF.get(name, "")))
                at = np.flatnonzero(_bits({name + ".mask": stored}, name + ".mask", count, where))
                values = _with_exceptions(members, name + ".values", np.dtype(np.int64) if name in RELATIVE else dtype, where)
                if values.shape[0] != at.shape[0]:
                    raise DataError(f"`{name}.values` holds {values.shape[0]:,} entries, its mask marks {at.shape[0]:,}", _RECOMPILE, where)
                if name in RELATIVE:
                    values = values.astype(np.int64) + (at // shape[1] if len(shape) == 2 else at)
                out = np.full(count, -1, dtype=dtype)
                out[at] = _fit(values, dtype, name, where)
                arrays[name] = out.reshape(shape)
                continue
            values = _with_exceptions(members, name, dtype, where)
            if values.shape[0] != count:
                raise DataError(f"`{name}` holds {values.shape[0]:,} entries, expected {count:,}", _RECOMPILE, where)
            if name in DELTA:
                # In the table's own dtype: every partial sum of an honest file is one of its
                # entries, so nothing wraps; a crafted file that wraps is a file of other values,
                # which the range checks after decoding see like any other.
                values = np.cumsum(values, dtype=dtype, out=values if values.dtype == dtype and values.base is None else None)
            arrays[name] = _fit(values, dtype, name, where).reshape(shape)
    if "product_update" in members:
        arrays["product_index"] = _product_index(arrays, sizes, where)
    return arrays


def _product_index(arrays: Mapping[str, np.ndarray], sizes: Mapping[str, int], where: str | None) -> np.ndarray:
    """`product_index`, the inverse of `product_world_state` and `product_monitor_state`
    (check_product then refuses a pair held by two product states)."""
    for name, size in (("product_world_state", sizes["W"]), ("product_monitor_state", sizes["M"])):
        array = arrays[name]
        if array.size and (int(array.min()) < 0 or int(array.max()) >= size):
            raise DataError(f"`{name}` holds an index outside 0..{size - 1}", _RECOMPILE, where)
    index = np.full((sizes["W"], sizes["M"]), -1, dtype=PRODUCT_ARRAYS["product_index"][0])
    index[arrays["product_world_state"], arrays["product_monitor_state"]] = np.arange(sizes["S"], dtype=index.dtype)
    return index


def _check_input_file(where: str) -> int:
    """The size of a readable regular file at `where`, or the DataError saying what it is."""
    try:
        info = os.stat(where)
    except FileNotFoundError:
        raise DataError("no such file", "compile a spec first: shieldlang compile SPEC -o ARTIFACT", where) from None
    except OSError as error:
        raise DataError(f"cannot read the file: {error.strerror or error}", None, where) from None
    if stat.S_ISDIR(info.st_mode):
        raise DataError("this is a folder, not an artifact", "give the .npz file `shieldlang compile` wrote", where)
    if not stat.S_ISREG(info.st_mode):
        raise DataError(f"this is {_file_kind(info.st_mode)}, not an artifact file", "give the .npz file `shieldlang compile` wrote", where)
    try:
        with open(where, "rb") as handle:
            head = handle.read(512)
    except PermissionError:
        raise DataError("permission denied", "check that the file is readable", where) from None
    except OSError as error:
        raise DataError(f"cannot read the file: {error.strerror or error}", None, where) from None
    if head.startswith(b"\x93NUMPY"):
        raise DataError("this is a single numpy array (.npy), not a shield artifact", _RECOMPILE, where)
    if not head.startswith(b"PK"):
        if _looks_like_spec(where, head):
            raise DataError(
                "this is a spec (.shield), not a compiled artifact",
                f"compile it first: shieldlang compile {where} -o SHIELD.npz, or in Python shieldlang.compile({where!r})",
                where,
            )
        what = "it is empty" if not head else "it is not an .npz (zip) file"
        raise DataError(f"this is not a shield artifact: {what}", _RECOMPILE, where)
    return info.st_size


def _looks_like_spec(where: str, head: bytes) -> bool:
    if where.endswith(".shield"):
        return True
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    words = [line.split()[0] for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    return bool(words) and words[0] in ("shield", "world")


@contextlib.contextmanager
def _open_zip(where: str) -> Iterator[zipfile.ZipFile]:
    try:
        archive = zipfile.ZipFile(where)
    except Exception as error:  # BadZipFile, OSError, ValueError, EOFError: a damaged directory
        raise DataError(f"this is not a readable shield artifact (.npz): {_reason(error)}", _RECOMPILE, where) from None
    try:
        yield archive
    finally:
        archive.close()


def _infos(archive: zipfile.ZipFile, where: str) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by name (without `.npy`); a name held twice is refused."""
    infos: dict[str, zipfile.ZipInfo] = {}
    for info in archive.infolist():
        name = info.filename.removesuffix(".npy")
        if name in infos:
            raise DataError(f"the artifact holds `{name}` twice", _RECOMPILE, where)
        infos[name] = info
    return infos


def _members(infos: Mapping[str, zipfile.ZipInfo], where: str, max_bytes: int, *, encoded: bool = False) -> dict[str, zipfile.ZipInfo]:
    """The members to read, by name (the arrays' own, or with `encoded` the `shieldlang/3`
    members holding them); refused before reading when any is missing, is compressed in a way
    numpy never writes, or when together they declare more than `max_bytes` uncompressed."""

    def held(names: Any) -> list[str]:
        return member_names(tuple(names)) if encoded else list(names)

    missing = [n for n in ("meta", *held(ARRAYS)) if n not in infos]
    if missing:
        raise DataError("this is not a shield artifact: it lacks " + ", ".join(f"`{n}`" for n in missing), _RECOMPILE, where)
    witnesses = [n for n in held(WITNESS_ARRAYS) if n in infos]
    if witnesses and len(witnesses) != len(held(WITNESS_ARRAYS)):
        lacking = ", ".join(f"`{n}`" for n in held(WITNESS_ARRAYS) if n not in infos)
        raise DataError(f"the artifact has some of the witness arrays but lacks {lacking}", _RECOMPILE, where)
    product = [n for n in held(PRODUCT_ARRAYS) if n in infos]
    if product and len(product) != len(held(PRODUCT_ARRAYS)):
        lacking = ", ".join(f"`{n}`" for n in held(PRODUCT_ARRAYS) if n not in infos)
        raise DataError(f"the artifact has some of the product arrays but lacks {lacking}", _RECOMPILE, where)
    names: tuple[str, ...] = ("meta", *held(ARRAYS), *witnesses, *product)
    if encoded:  # an integer member's exceptions (`_narrow_member`): both or neither
        for name in names[1:]:
            pair = [n for n in (name + ".at", name + ".big") if n in infos]
            if len(pair) == 1:
                raise DataError(f"the artifact has `{pair[0]}` but lacks its partner", _RECOMPILE, where)
            names += tuple(pair)
    wanted = [infos[n] for n in names]
    for info in wanted:
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise DataError(f"`{info.filename}` uses a compression numpy never writes", _RECOMPILE, where)
    declared = sum(info.file_size for info in wanted)
    if declared > max_bytes:
        raise DataError(
            f"the artifact declares {declared:,} bytes uncompressed, more than the {max_bytes:,} allowed; "
            "refused before reading (a zip bomb, or tables far larger than any compiled spec)",
            "if you trust this file and have the memory, pass a larger max_bytes to load_tables",
            where,
        )
    return {n: infos[n] for n in names}


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, dtype: np.dtype[Any] | tuple[np.dtype[Any], ...], ndim: int, where: str
) -> np.ndarray:
    """One `.npy` member, read only after its header's dtype, rank and size check out against
    the member's declared size (so the header cannot make numpy allocate more than the file
    holds). Object arrays are refused without reading a byte of them."""
    name = info.filename.removesuffix(".npy")
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                header = np.lib.format.read_array_header_1_0(member, max_header_size=_HEADER_LIMIT)
            elif version == (2, 0):
                header = np.lib.format.read_array_header_2_0(member, max_header_size=_HEADER_LIMIT)
            else:
                raise DataError(f"`{name}` is in .npy version {version}, which shieldlang does not read", _RECOMPILE, where)
            shape, fortran, found = header
            offset = member.tell()
            _check_header(name, shape, found, dtype, ndim, where)
            count = 1
            for side in shape:
                count *= int(side)
            nbytes = count * found.itemsize
            if offset + nbytes != info.file_size:
                raise DataError(
                    f"`{name}` says it holds {shape} {found} ({nbytes:,} bytes) but its member has {info.file_size - offset:,}",
                    _RECOMPILE,
                    where,
                )
            buffer = bytearray(nbytes)
            filled = 0
            while filled < nbytes:
                chunk = member.read(min(1 << 22, nbytes - filled))
                if not chunk:
                    raise DataError(f"`{name}` is cut short", _RECOMPILE, where)
                buffer[filled : filled + len(chunk)] = chunk
                filled += len(chunk)
            member.read(1)  # reach the end, so zipfile checks the CRC
    except DataError:
        raise
    except Exception as error:  # zlib.error, BadZipFile (CRC), EOFError, ValueError from the header parser
        raise DataError(f"this shield artifact is damaged (`{name}`): {_reason(error)}", _RECOMPILE, where) from None
    array = np.frombuffer(buffer, dtype=found)
    return array.reshape(shape, order="F" if fortran else "C")


def _check_header(
    name: str, shape: Any, found: np.dtype[Any], dtype: np.dtype[Any] | tuple[np.dtype[Any], ...], ndim: int, where: str
) -> None:
    if found.hasobject:
        raise DataError(f"`{name}` holds Python objects; an artifact never does, and shieldlang will not unpickle them", _RECOMPILE, where)
    dtypes = dtype if isinstance(dtype, tuple) else (dtype,)
    if name == "meta" and ndim == 0:
        if found.kind != "U" or found.byteorder == ">":
            raise DataError("the artifact's `meta` is not a JSON string", _RECOMPILE, where)
    elif found not in dtypes:
        expected = " or ".join(str(d) for d in dtypes)
        raise DataError(f"`{name}` has dtype {found}, expected {expected}", _RECOMPILE, where)
    if len(shape) != ndim:
        what = "a JSON string" if name == "meta" else f"a {ndim}-d array"
        raise DataError(f"`{name}` must be {what}, not shape {tuple(shape)}", _RECOMPILE, where)


def _reason(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:200] if text else type(error).__name__


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _parse_meta(meta_array: np.ndarray | str, where: str) -> dict[str, Any]:
    text = meta_array if isinstance(meta_array, str) else str(meta_array[()])
    try:
        raw = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise DataError("the artifact's `meta` nests too deeply to be a shield's", _RECOMPILE, where) from None
    except ValueError as error:
        raise DataError(f"the artifact's `meta` is not valid JSON: {_reason(error)}", _RECOMPILE, where) from None
    if not isinstance(raw, dict):
        raise DataError("the artifact's `meta` is not a JSON object", _RECOMPILE, where)
    fmt = raw.get("format")
    if fmt not in READ_FORMATS:
        found = f"`{fmt}`" if isinstance(fmt, str) else "none"
        raise DataError(
            f"unsupported artifact format {found}; this shieldlang reads " + " and ".join(f"`{f}`" for f in READ_FORMATS),
            "compile the spec again with this version of shieldlang",
            where,
        )
    try:
        json.dumps(raw)  # the checksum re-encodes it: deep nesting must fail here, cleanly
    except RecursionError:
        raise DataError("the artifact's `meta` nests too deeply to be a shield's", _RECOMPILE, where) from None
    return raw


def _check_shapes(arrays: Mapping[str, np.ndarray], where: str) -> None:
    n_states, n_actions = arrays["safe"].shape
    if n_states < 1 or n_actions < 1:
        raise DataError(f"`safe` has shape {arrays['safe'].shape}: a shield needs at least one state and one action", _RECOMPILE, where)
    sizes = {"S": n_states, "A": n_actions}
    if "product_update" in arrays:
        update = arrays["product_update"]
        sizes.update(M=int(update.shape[0]), L=int(update.shape[1]), W=int(arrays["product_letter"].shape[0]))
    optional = (*WITNESS_ARRAYS.items(), *PRODUCT_ARRAYS.items())
    for name, (_, dims) in (*ARRAYS.items(), *((n, w) for n, w in optional if n in arrays)):
        shape = tuple(sizes[d] for d in dims)
        if arrays[name].shape != shape:
            raise DataError(f"`{name}` has shape {arrays[name].shape}, expected {shape}", _RECOMPILE, where)


def _check_values(arrays: Mapping[str, np.ndarray], meta: Meta, where: str) -> None:
    """Every index in the tables points at something that exists."""
    n_states, n_actions = arrays["safe"].shape
    limits = {
        "preferred": (-1, n_actions - 1, "an action"),
        "preference_rule": (-1, len(meta.preference_rules) - 1, "a preference rule"),
        "violation": (LEAVES_WINNING, len(meta.safety_rules) - 1, "a safety rule"),
        "violation_state": (-1, n_states - 1, "a state"),
        "forced_in": (-2, n_states, "a number of moves"),
        "witness_action": (-1, n_actions - 1, "an action"),
        "witness_next": (-1, n_states - 1, "a state"),
    }
    for name, (low, high, what) in limits.items():
        if name not in arrays:
            continue
        array = arrays[name]
        if array.size and (int(array.min()) < low or int(array.max()) > high):
            raise DataError(f"`{name}` holds {what} index outside {low}..{high}", _RECOMPILE, where)


def _product_of(arrays: dict[str, np.ndarray], raw: dict[str, Any], where: str) -> ProductMap | None:
    """The product map of a `shieldlang/2` artifact (popped from `arrays` and the meta), or None."""
    names = raw.pop(MONITOR_NAMES_KEY, None)
    if "product_update" not in arrays:
        if names is not None:
            raise DataError("the artifact's meta names monitor states but it has no product arrays", _RECOMPILE, where)
        return None
    if raw.get("format") == "shieldlang/1":
        raise DataError("a `shieldlang/1` artifact cannot hold a product map (history came with `shieldlang/2`)", _RECOMPILE, where)
    if names is None:
        names = []
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataError("meta `monitor_names` must be a list of strings", _RECOMPILE, where)
    parts = {name.removeprefix("product_"): arrays.pop(name) for name in PRODUCT_ARRAYS}
    return ProductMap(**parts, monitor_names=tuple(names))


def check_product(product: ProductMap, n_states: int, n_actions: int, n_rules: int, where: str | None = None) -> None:
    """Refuse a product map that does not fit tables of `n_states` x `n_actions` (with
    `n_rules` safety rules): wrong shapes, indices out of range, or a product state that is not
    the one `index` gives for its (world state, monitor state) pair. Whole-array numpy."""
    if not isinstance(product, ProductMap):
        raise DataError(f"tables.product must be a ProductMap, got {type(product).__name__}", _RECOMPILE, where)
    arrays = {name: np.asarray(getattr(product, name.removeprefix("product_"))) for name in PRODUCT_ARRAYS}
    for name, array in arrays.items():
        if not np.issubdtype(array.dtype, np.integer):
            raise DataError(f"`{name}` must hold integers, not {array.dtype}", _RECOMPILE, where)
    update = arrays["product_update"]
    if update.ndim != 3 or update.shape[0] < 1 or update.shape[1] < 1 or update.shape[2] != n_actions:
        raise DataError(f"`product_update` has shape {update.shape}, expected (M, L, {n_actions}) with M, L >= 1", _RECOMPILE, where)
    n_monitors, n_letters = int(update.shape[0]), int(update.shape[1])
    n_world = int(arrays["product_letter"].reshape(-1).shape[0])
    sizes = {"S": n_states, "A": n_actions, "W": n_world, "M": n_monitors, "L": n_letters}
    for name, (_, dims) in PRODUCT_ARRAYS.items():
        shape = tuple(sizes[d] for d in dims)
        if arrays[name].shape != shape:
            raise DataError(f"`{name}` has shape {arrays[name].shape}, expected {shape}", _RECOMPILE, where)
    if n_world < 1:
        raise DataError("`product_letter` is empty: a product needs at least one world state", _RECOMPILE, where)
    limits = {
        "product_world_state": (0, n_world - 1, "a world state"),
        "product_monitor_state": (0, n_monitors - 1, "a monitor state"),
        "product_letter": (0, n_letters - 1, "a letter"),
        "product_update": (0, n_monitors - 1, "a monitor state"),
        "product_initial": (0, n_monitors - 1, "a monitor state"),
        "product_index": (-1, n_states - 1, "a product state"),
        "product_violated": (-1, n_rules - 1, "a safety rule"),
    }
    for name, (low, high, what) in limits.items():
        array = arrays[name]
        if array.size and (int(array.min()) < low or int(array.max()) > high):
            raise DataError(f"`{name}` holds {what} index outside {low}..{high}", _RECOMPILE, where)
    index = arrays["product_index"]
    back = index[arrays["product_world_state"], arrays["product_monitor_state"]]
    wrong = np.flatnonzero(back != np.arange(n_states))
    if wrong.size or int(np.count_nonzero(index >= 0)) != n_states:
        place = f" (first at product state {int(wrong[0])})" if wrong.size else ""
        raise DataError(
            f"`product_index` and `product_world_state`/`product_monitor_state` disagree{place}: "
            "each product state must be the index of its own (world state, monitor state) pair, and only those",
            _RECOMPILE,
            where,
        )
    if product.monitor_names and len(product.monitor_names) != n_monitors:
        raise DataError(f"meta `monitor_names` has {len(product.monitor_names)} names for {n_monitors} monitor states", _RECOMPILE, where)


# ---------------------------------------------------------------- against a spec


def check_matches(tables: CompiledTables, spec: Any, where: str = "artifact") -> None:
    """Refuse tables compiled for another world, or from a spec whose rules, cells or
    templates have changed since (`spec` a Spec, or a WorldModel when only the world is at
    hand). An edit the shield cannot depend on (a comment, a reward, the name) is no change."""
    from shieldlang.lang.spec import GridLayout, Spec
    from shieldlang.lang.syntax import GymWorld
    from shieldlang.worlds.model import WorldModel

    meta = tables.meta
    world = meta.world or WorldMeta("unknown")
    if isinstance(spec, WorldModel):
        sizes = (spec.n_states, spec.n_actions)
        if tables.product is not None and sizes == (tables.product.n_world_states, tables.n_actions):
            sizes = (tables.n_states, tables.n_actions)  # the world of a product's tables
        if (tables.n_states, tables.n_actions) != sizes or (spec.shape is not None and meta.shape not in (None, spec.shape)):
            raise DataError(
                f"the artifact has {tables.n_states} states and {tables.n_actions} actions, this world {sizes[0]} and {sizes[1]}",
                _RECOMPILE,
                where,
            )
        return
    if not isinstance(spec, Spec):
        raise DataError(f"cannot check an artifact against {type(spec).__name__}", "pass the Spec it was compiled from")
    if isinstance(spec.world, GridLayout):
        mine = WorldMeta("grid", spec.world.rows, spec.world.cols)
        if (world.kind, world.rows, world.cols) != (mine.kind, mine.rows, mine.cols):
            raise DataError(
                f"the artifact was compiled for a {world.describe()} world, not this spec's {mine.describe()} world",
                _RECOMPILE,
                where,
            )
    else:
        # gym (and the v2 worlds that name an environment: minigrid); a world without an id
        # (prism) is told apart by its spec blocks below
        env_id = getattr(spec.world, "env_id", getattr(spec.world, "path", None))  # a PRISM world's id is its path
        kind = "gym" if isinstance(spec.world, GymWorld) else world.kind
        if world.kind != kind or world.id != env_id:
            raise DataError(f"the artifact was compiled for a {world.describe()} world, not this spec's `{env_id}`", _RECOMPILE, where)
    if meta.spec_blocks:
        fresh = spec_blocks(spec)
        changed = [block for block in BLOCKS if meta.spec_blocks.get(block) != fresh[block]]
        if changed:
            raise DataError(_stale_message(meta, spec, changed), _RECOMPILE, where)
    elif meta.spec_sha256 != spec.sha256:  # an artifact written before spec_blocks
        raise DataError(_stale_message(meta, spec, []), _RECOMPILE, where)


def _stale_message(meta: Meta, spec: Any, changed: list[str]) -> str:
    if meta.name and meta.name != spec.name:
        source = f"the spec `{meta.name}`, not from {spec.filename} (`{spec.name}`)"
    else:
        source = f"an older version of {spec.filename}"
    if not changed:
        return f"the artifact is stale: it was compiled from {source}"
    blocks = " and ".join(f"`{b}`" for b in changed) if len(changed) <= 2 else ", ".join(f"`{b}`" for b in changed)
    noun = "block has" if len(changed) == 1 else "blocks have"
    return f"the artifact is stale: it was compiled from {source}; its {blocks} {noun} changed since"


#: Meta entries that may differ between an artifact and a fresh compile of the same shield.
_INCIDENTAL = frozenset({"name", "spec_sha256", "format", CHECKSUM_KEY, HMAC_KEY})


def _compare_products(mine: ProductMap | None, theirs: ProductMap | None, where: str, source: str) -> None:
    edited = "the file was edited after compiling"
    hint = "compile it again; to ship artifacts others cannot edit unnoticed, sign them (compile --key-file)"
    if (mine is None) != (theirs is None):
        has = "has a product map" if mine is not None else "has no product map"
        raise DataError(f"the artifact {has}, but {source} compiles to {'none' if theirs is None else 'one'}", _RECOMPILE, where)
    if mine is None or theirs is None:
        return
    for name in PRODUCT_ARRAYS:
        attr = name.removeprefix("product_")
        a, b = np.asarray(getattr(mine, attr)), np.asarray(getattr(theirs, attr))
        if a.shape != b.shape or not np.array_equal(a, b):
            raise DataError(f"the artifact's `{name}` differs from what {source} compiles to; {edited}", hint, where)
    if tuple(mine.monitor_names) != tuple(theirs.monitor_names):
        raise DataError(f"the artifact's meta `{MONITOR_NAMES_KEY}` differs from what {source} compiles to; {edited}", hint, where)


def compare_tables(loaded: CompiledTables, fresh: CompiledTables, where: str = "artifact", source: str = "the spec") -> None:
    """Refuse `loaded` unless it holds exactly the tables `fresh` (compiled from the spec just
    now) holds: what `Shield.load(path, spec=spec)` runs, since a checksum anyone can
    recompute does not show the tables were not edited."""
    from shieldlang.worlds.model import describe_state

    witnesses = tuple(WITNESS_ARRAYS) if loaded.has_witnesses and fresh.has_witnesses else ()
    for name in (*ARRAYS, *witnesses):
        mine, theirs = np.asarray(getattr(loaded, name)), np.asarray(getattr(fresh, name))
        if mine.shape != theirs.shape:
            raise DataError(f"the artifact's `{name}` has shape {mine.shape}, {source} compiles to {theirs.shape}", _RECOMPILE, where)
        differ = np.argwhere(mine != theirs)
        if differ.size:
            first = tuple(int(i) for i in differ[0])
            place = describe_state(first[0], fresh.shape)
            if len(first) == 2:
                place += f", action {fresh.action_names[first[1]]}"
            raise DataError(
                f"the artifact's tables differ from what {source} compiles to: `{name}` differs in {len(differ)} "
                f"entr{'y' if len(differ) == 1 else 'ies'} (first at {place}); the file was edited after compiling",
                "compile it again; to ship artifacts others cannot edit unnoticed, sign them (compile --key-file)",
                where,
            )
    _compare_products(loaded.product, fresh.product, where, source)
    mine_meta, fresh_meta = loaded.meta.to_json(), fresh.meta.to_json()
    for key in sorted(set(mine_meta) | set(fresh_meta)):
        if key not in _INCIDENTAL and mine_meta.get(key) != fresh_meta.get(key):
            raise DataError(
                f"the artifact's meta `{key}` differs from what {source} compiles to; the file was edited after compiling",
                "compile it again; to ship artifacts others cannot edit unnoticed, sign them (compile --key-file)",
                where,
            )
