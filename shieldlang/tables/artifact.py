"""The compiled artifact: `CompiledTables` as one `.npz` file (docs/design.md, "The compiled artifact").

Arrays `safe, winning, preferred, preference_rule, violation, violation_state, terminal`, and
`meta`, a 0-d unicode array holding JSON. Nothing is pickled: the file loads with
`numpy.load(path, allow_pickle=False)`. `meta["tables_sha256"]` is a SHA-256 over every array
(name, dtype, shape, bytes) and the rest of the meta, so an edited file is refused rather than
silently giving a different shield. Every problem with a file is a `DataError`, never a
traceback.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.tables.compiled import FORMAT, CompiledTables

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

CHECKSUM_KEY = "tables_sha256"

_RECOMPILE = "compile the spec again: shieldlang compile SPEC -o ARTIFACT"


def tables_checksum(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    """SHA-256 of the arrays (fixed order, with dtype and shape) and of the meta without the
    checksum itself."""
    digest = hashlib.sha256()
    for name in ARRAYS:
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{array.dtype.str}:{array.shape}\n".encode())
        digest.update(array.tobytes())
    rest = {k: v for k, v in meta.items() if k != CHECKSUM_KEY}
    digest.update(json.dumps(rest, sort_keys=True, ensure_ascii=False).encode("utf-8"))
    return digest.hexdigest()


def save_tables(tables: CompiledTables, path: str | os.PathLike[str]) -> None:
    """Write `tables` to `path` (compressed npz, written to a temporary file then renamed, so a
    crash never leaves half an artifact)."""
    arrays: dict[str, np.ndarray] = {}
    for name, (dtype, _) in ARRAYS.items():
        arrays[name] = np.ascontiguousarray(np.asarray(getattr(tables, name)).astype(dtype, copy=False))
    meta = {k: v for k, v in dict(tables.meta).items() if k != CHECKSUM_KEY}
    meta.setdefault("format", FORMAT)
    try:
        meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
        text = json.dumps(meta, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise DataError(f"the tables' meta cannot be stored as JSON: {error}", where=str(path)) from None
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    try:
        handle, temporary = tempfile.mkstemp(prefix=".shieldlang-", suffix=".npz", dir=directory)
    except FileNotFoundError:
        raise DataError("the folder to write the artifact into does not exist", where=str(path)) from None
    except PermissionError:
        raise DataError("permission denied: cannot write here", where=str(path)) from None
    try:
        with os.fdopen(handle, "wb") as file:
            _write_npz(file, {"meta": np.array(text), **arrays})
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes it private; give it the usual mode
        os.replace(temporary, target)
    except IsADirectoryError:
        os.unlink(temporary)
        raise DataError("this is a directory; give a file name ending in .npz", where=str(path)) from None
    except OSError as error:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise DataError(f"cannot write the artifact: {error.strerror or error}", where=str(path)) from None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_npz(file: Any, arrays: Mapping[str, np.ndarray]) -> None:
    """What `np.savez_compressed` writes, at zlib level 1: the tables are long runs of the
    same few values, so level 1 is about as small and several times faster."""
    with zipfile.ZipFile(file, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, array in arrays.items():
            with archive.open(name + ".npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)


def load_tables(path: str | os.PathLike[str], spec: Any = None) -> CompiledTables:
    """Read and validate an artifact. With `spec`, refuse one compiled for another world or
    another version of the spec."""
    where = str(path)
    file = Path(path)
    if file.is_dir():
        raise DataError("this is a directory, not an artifact", "give the .npz file `shieldlang compile` wrote", where)
    if not file.exists():
        raise DataError("no such file", "compile a spec first: shieldlang compile SPEC -o ARTIFACT", where)
    try:
        with open(file, "rb") as handle:
            magic = handle.read(6)
    except PermissionError:
        raise DataError("permission denied", "check that the file is readable", where) from None
    except OSError as error:
        raise DataError(f"cannot read the file: {error.strerror or error}", None, where) from None
    if magic.startswith(b"\x93NUMPY"):
        raise DataError("this is a single numpy array (.npy), not a shield artifact", _RECOMPILE, where)
    if not magic.startswith(b"PK"):
        what = "it is empty" if not magic else "it is not an .npz (zip) file"
        raise DataError(f"this is not a shield artifact: {what}", _RECOMPILE, where)
    try:
        data = np.load(file, allow_pickle=False)
    except Exception as error:  # BadZipFile, EOFError, ValueError, OSError, zlib.error, ...
        raise DataError(f"this is not a readable shield artifact (.npz): {_reason(error)}", _RECOMPILE, where) from None
    try:
        names = set(data.files)
        missing = [n for n in ("meta", *ARRAYS) if n not in names]
        if missing:
            raise DataError(
                "this is not a shield artifact: it lacks " + ", ".join(f"`{n}`" for n in missing),
                _RECOMPILE,
                where,
            )
        arrays = {name: data[name] for name in ARRAYS}
        meta_array = data["meta"]
    except DataError:
        raise
    except Exception as error:  # a damaged member fails in zipfile, zlib or the npy header parser
        raise DataError(f"this shield artifact is damaged: {_reason(error)}", _RECOMPILE, where) from None
    finally:
        data.close()

    meta = _read_meta(meta_array, where)
    _check_arrays(arrays, where)
    expected = meta.get(CHECKSUM_KEY)
    if not isinstance(expected, str):
        raise DataError("the artifact has no checksum (meta `tables_sha256`)", _RECOMPILE, where)
    if tables_checksum(arrays, meta) != expected:
        raise DataError(
            "the artifact's contents do not match its checksum: the file was edited or damaged",
            _RECOMPILE,
            where,
        )
    _check_meta(meta, arrays, where)
    tables = CompiledTables(meta=meta, **arrays)
    if spec is not None:
        check_matches(tables, spec, where)
    return tables


def _reason(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _read_meta(meta_array: np.ndarray, where: str) -> dict[str, Any]:
    if meta_array.shape != () or meta_array.dtype.kind != "U":
        raise DataError("the artifact's `meta` is not a JSON string", _RECOMPILE, where)
    try:
        meta = json.loads(str(meta_array))
    except ValueError as error:
        raise DataError(f"the artifact's `meta` is not valid JSON: {error}", _RECOMPILE, where) from None
    if not isinstance(meta, dict):
        raise DataError("the artifact's `meta` is not a JSON object", _RECOMPILE, where)
    fmt = meta.get("format")
    if fmt != FORMAT:
        found = f"`{fmt}`" if isinstance(fmt, str) else "none"
        raise DataError(
            f"unsupported artifact format {found}; this shieldlang reads `{FORMAT}`",
            "compile the spec again with this version of shieldlang",
            where,
        )
    return meta


def _check_arrays(arrays: Mapping[str, np.ndarray], where: str) -> None:
    safe = arrays["safe"]
    if safe.ndim != 2:
        raise DataError(f"`safe` must be a 2-d [states, actions] array, not shape {safe.shape}", _RECOMPILE, where)
    n_states, n_actions = safe.shape
    sizes = {"S": n_states, "A": n_actions}
    for name, (dtype, dims) in ARRAYS.items():
        array = arrays[name]
        shape = tuple(sizes[d] for d in dims)
        if array.dtype != dtype:
            raise DataError(f"`{name}` has dtype {array.dtype}, expected {dtype}", _RECOMPILE, where)
        if array.shape != shape:
            raise DataError(f"`{name}` has shape {array.shape}, expected {shape}", _RECOMPILE, where)


def _check_meta(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], where: str) -> None:
    n_states, n_actions = arrays["safe"].shape
    actions = meta.get("actions")
    if actions is not None and (not isinstance(actions, list) or len(actions) != n_actions):
        raise DataError(f"meta `actions` must name the {n_actions} actions", _RECOMPILE, where)
    world = meta.get("world")
    if not isinstance(world, dict):
        raise DataError("meta `world` is missing", _RECOMPILE, where)
    if world.get("kind") == "grid":
        rows, cols = world.get("rows"), world.get("cols")
        if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != n_states:
            raise DataError(f"meta `world` says {rows} x {cols} but the tables have {n_states} states", _RECOMPILE, where)
    preferred = arrays["preferred"]
    if preferred.size and (int(preferred.min()) < -1 or int(preferred.max()) >= n_actions):
        raise DataError("`preferred` holds an action index out of range", _RECOMPILE, where)
    state = arrays["violation_state"]
    if state.size and (int(state.min()) < -1 or int(state.max()) >= n_states):
        raise DataError("`violation_state` holds a state index out of range", _RECOMPILE, where)


def check_matches(tables: CompiledTables, spec: Any, where: str = "artifact") -> None:
    """Refuse tables compiled for another world or another version of `spec` (a Spec, or a
    WorldModel when only the world is at hand)."""
    from shieldlang.lang.spec import GridLayout, Spec
    from shieldlang.worlds.model import WorldModel

    meta = tables.meta
    world = meta.get("world") or {}
    if isinstance(spec, WorldModel):
        sizes = (spec.n_states, spec.n_actions)
        if (tables.n_states, tables.n_actions) != sizes or (spec.shape is not None and tables.shape not in (None, spec.shape)):
            raise DataError(
                f"the artifact has {tables.n_states} states and {tables.n_actions} actions, this world {sizes[0]} and {sizes[1]}",
                _RECOMPILE,
                where,
            )
        return
    if not isinstance(spec, Spec):
        raise DataError(f"cannot check an artifact against {type(spec).__name__}", "pass the Spec it was compiled from")
    if isinstance(spec.world, GridLayout):
        mine = {"kind": "grid", "rows": spec.world.rows, "cols": spec.world.cols}
        theirs = {k: world.get(k) for k in mine}
        if theirs != mine:
            raise DataError(
                f"the artifact was compiled for a {_world_text(world)} world, not this spec's {_world_text(mine)} world",
                _RECOMPILE,
                where,
            )
    else:
        env_id = getattr(spec.world, "env_id", None)
        if world.get("kind") != "gym" or world.get("id") != env_id:
            raise DataError(
                f"the artifact was compiled for a {_world_text(world)} world, not this spec's `{env_id}`",
                _RECOMPILE,
                where,
            )
    if meta.get("spec_sha256") != spec.sha256:
        compiled_from = meta.get("name")
        if compiled_from and compiled_from != spec.name:
            message = f"the artifact was compiled from the spec `{compiled_from}`, not from {spec.filename} (`{spec.name}`)"
        else:
            message = f"the artifact was compiled from a different version of {spec.filename}"
        raise DataError(message, _RECOMPILE, where)


def _world_text(world: Mapping[str, Any]) -> str:
    if world.get("kind") == "grid":
        return f"{world.get('rows')} x {world.get('cols')} grid"
    if world.get("kind") == "gym":
        return f"gym `{world.get('id')}`"
    return "unknown"
