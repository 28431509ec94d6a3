"""HDF5 persistence shared by the emulators: atomic writes, checked opens (no pickle:
arrays and attributes only)."""

from __future__ import annotations

import json
import os
from contextlib import contextmanager

from .transit_errors import SurrogateError


@contextmanager
def atomic_file(path, fmt: str, version: int, params: dict, provenance: dict | None):
    """An h5py file written to a temporary name and moved onto ``path`` when the block
    ends without error (a failed save leaves nothing behind), with the format, version,
    parameters and provenance attributes already set."""
    import h5py

    tmp = f"{os.fspath(path)}.tmp{os.getpid()}"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = fmt
            f.attrs["format_version"] = version
            f.attrs["params_json"] = json.dumps(params)
            f.attrs["provenance_json"] = json.dumps(provenance or {}, sort_keys=True)
            yield f
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def open_checked(path, fmt: str, version: int, what: str):
    """Open ``path`` read-only and check it is a ``fmt`` file of ``version``."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise SurrogateError(f"{path}: no such {what} file") from None
    except OSError as exc:
        raise SurrogateError(f"{path}: not a readable HDF5 file ({' '.join(str(exc).split())})") from None
    if f.attrs.get("format") != fmt:
        f.close()
        raise SurrogateError(f"{path}: not a {what} (no format={fmt!r} attribute)")
    if int(f.attrs.get("format_version", -1)) != version:
        v = f.attrs.get("format_version")
        f.close()
        raise SurrogateError(f"{path}: unsupported {what} format_version {v}")
    return f
