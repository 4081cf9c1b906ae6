"""Artefacts of a trained component: ``weights.npz`` (plain arrays, read without pickle) and ``card.json``
(what it was trained on and how: the settings, a hash of the data, the losses, the versions, and the
SHA-256 of weights.npz). A component is reused only when its fingerprint (data + settings) is the one in
the card and the weights are the ones the card names; anything else is trained again, never loaded."""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import zipfile
from pathlib import Path

import numpy as np

from hilo_cli import __version__

FORMAT = 1  # of the artefacts; part of every fingerprint, so a new format retrains
WEIGHTS, CARD = "weights.npz", "card.json"
MAX_ARTEFACT_BYTES = 200_000_000


def fingerprint(kind: str, settings: dict, *arrays: np.ndarray) -> str:
    """SHA-256 of what decides a trained component: its kind and settings (canonical JSON) and its data."""
    h = hashlib.sha256(json.dumps({"format": FORMAT, "kind": kind, "settings": settings}, sort_keys=True).encode())
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(str(a.shape).encode() + b"\0" + a.tobytes())
    return h.hexdigest()


def versions() -> dict:
    out = {"hilo": __version__, "python": platform.python_version(), "numpy": np.__version__}
    import sys

    for mod, key in (("torch", "torch"), ("sklearn", "scikit-learn"), ("casadi", "casadi")):
        if mod in sys.modules:
            out[key] = getattr(sys.modules[mod], "__version__", "?")
    return out


def weights_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def write(folder: Path, arrays: dict[str, np.ndarray], card: dict) -> None:
    """Writes weights.npz and card.json into ``folder`` (created); the card records the weights' hash."""
    folder.mkdir(parents=True, exist_ok=True)
    data = weights_bytes(arrays)
    card = {**card, "weights_sha256": hashlib.sha256(data).hexdigest()}
    (folder / WEIGHTS).write_bytes(data)
    (folder / CARD).write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")


def _check_sizes(data: bytes) -> None:
    """Every member's size from the zip directory and its .npy header, before anything is decompressed: a
    small archive can unpack to gigabytes."""
    total = 0
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        for info in z.infolist():
            with z.open(info) as member:
                version = np.lib.format.read_magic(member)
                read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = read_header(member)
            total += int(np.prod(shape, dtype=np.float64)) * max(dtype.itemsize, 1)
            if dtype.hasobject or total > MAX_ARTEFACT_BYTES:
                raise ValueError(f"member '{info.filename[:40]}' declares more than the {MAX_ARTEFACT_BYTES} bytes "
                                 "an artefact may hold, or objects")


def read(folder: Path, expected: str) -> tuple[dict[str, np.ndarray] | None, dict | None, str]:
    """(arrays, card, '') of the artefact in ``folder`` when its fingerprint is ``expected`` and its weights
    are intact; else (None, None, why it is not used)."""
    card_path, weights_path = folder / CARD, folder / WEIGHTS
    if not card_path.is_file() or not weights_path.is_file():
        return None, None, "not trained yet"
    try:
        if os.path.getsize(weights_path) > MAX_ARTEFACT_BYTES or os.path.getsize(card_path) > 10_000_000:
            return None, None, "the artefact is too large to be one of hilo's"
        card = json.loads(card_path.read_text(encoding="utf-8"))
        data = weights_path.read_bytes()
    except (OSError, UnicodeDecodeError, ValueError) as e:
        return None, None, f"the artefact cannot be read ({type(e).__name__})"
    if not isinstance(card, dict) or card.get("fingerprint") != expected:
        return None, None, "the data or the settings changed"
    if card.get("weights_sha256") != hashlib.sha256(data).hexdigest():
        return None, None, "weights.npz is not the file its card names (changed or corrupted)"
    try:
        _check_sizes(data)
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        return None, None, f"weights.npz cannot be read ({type(e).__name__}: {str(e)[:100]})"
    return arrays, card, ""
