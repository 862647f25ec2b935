"""Result files: atomic JSON / NPZ writes and the version record stored in every file.

No pickle anywhere: JSON for small records, NPZ (read with ``allow_pickle=False``) for arrays.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

from .exceptions import FileFormatError


def _read_umask() -> int:
    mask = os.umask(0o022)  # the only way to read it; restored at once (at import, single-threaded)
    os.umask(mask)
    return mask


#: Permissions of written files: what ``open()`` would give (mkstemp alone makes them 0600).
_FILE_MODE = 0o666 & ~_read_umask()

_PACKAGES = ("biped-oc", "pin", "numpy", "scipy", "meshcat", "example-robot-data", "cma")


def versions() -> dict:
    """Versions of Python and of the packages that shape the results."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def to_jsonable(obj):
    """``obj`` with numpy arrays and scalars, complex numbers, paths and non-finite floats made JSON-able."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__dataclass_fields__") and hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return {"real": obj.real.tolist(), "imag": obj.imag.tolist()}
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_, np.complexfloating)):
        obj = obj.item()
    if isinstance(obj, complex):
        return {"real": obj.real, "imag": obj.imag}
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json_atomic(path, obj) -> Path:
    """Write ``obj`` (numpy arrays allowed) as indented JSON, atomically (temp file + rename)."""
    text = json.dumps(to_jsonable(obj), indent=1, sort_keys=False)
    return _atomic_write(Path(path), lambda fh: fh.write(text.encode()))


def write_npz_atomic(path, **arrays) -> Path:
    """Write arrays to an ``.npz`` file atomically; object arrays are refused."""
    for k, a in arrays.items():
        if np.asarray(a).dtype == object:
            raise TypeError(f"array {k!r} has dtype object: not storable without pickle")
    return _atomic_write(Path(path), lambda fh: np.savez_compressed(fh, **arrays))


def read_json(path, what: str = "JSON file") -> dict:
    """Read a JSON object (a dict) or raise :class:`FileFormatError` naming the file and the problem."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise FileFormatError(f"{what} {path} does not exist") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"cannot read {what} {path}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{what} {path} is not valid JSON ({exc})") from exc
    if not isinstance(d, dict):
        raise FileFormatError(f"{what} {path} holds a JSON {type(d).__name__}, not an object")
    return d


def read_npz(path, what: str = "NPZ file") -> dict:
    """Read an ``.npz`` file with ``allow_pickle=False`` (:class:`FileFormatError` if it is not one)."""
    import zipfile

    path = Path(path)
    try:
        f = np.load(path, allow_pickle=False)
        if not hasattr(f, "files"):  # an .npy file: a single array
            raise FileFormatError(f"{what} {path} holds a single array, not an NPZ archive")
        with f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError as exc:
        raise FileFormatError(f"{what} {path} does not exist") from exc
    except FileFormatError:  # the single-array case above (a ValueError too): its own message
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        # numpy says "allow_pickle=False" for any file it cannot parse: never suggest unsafe loading
        raise FileFormatError(f"{what} {path} is not a readable NPZ archive (truncated, corrupt or another "
                              f"format: {type(exc).__name__})") from exc
