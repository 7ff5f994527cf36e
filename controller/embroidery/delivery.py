"""Delivering a design file to an embroidery machine's USB volume.

The sequence, each step checked: name (FAT32-safe, or made 8.3) and format
checked → volume present → enough free space → written under a temporary
name → fsync → renamed → folder fsynced → read back (cache dropped where the
platform allows) and SHA-256 compared → volume synced → ejected if asked.
A failure at any step leaves no temporary or half-written file behind and
raises :class:`~controller.errors.DeliveryError` saying what happened.
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from pathlib import Path

from embroform.progress import NEVER, CancelToken

from ..errors import DeliveryError
from ..transports import FolderTransport
from .names import check_fat_name, to_short_name

MACHINE_FORMATS = {".exp", ".dst", ".pes", ".jef", ".vp3", ".xxx", ".hus", ".vip", ".art", ".inf"}
"""Extensions embroidery machines read (Bernina: EXP with its INF, ART)."""

SPACE_MARGIN = 64 * 1024
"""Free space kept beyond the file itself (FAT cluster rounding, directory entries)."""


@dataclass(frozen=True)
class DeliveryReceipt:
    """What was delivered, and the proof it arrived intact."""

    name: str
    """File name on the volume."""
    path: Path
    size: int
    sha256: str
    """Hex digest of the file as read back from the volume (equal to the source's)."""
    eject: str
    """What happened about ejecting (``"not ejected: ..."`` or ``"ejected ..."``)."""
    companions: tuple[str, ...] = ()
    """Files delivered with the design (an EXP's INF colour file), verified the same way."""


COMPANIONS = {".exp": ".inf"}
"""A design of this extension is delivered with the file of the same stem and that extension, if present
(a Bernina reads an EXP's thread colours from its INF)."""


def deliver(
    design: str | Path | bytes,
    volume: FolderTransport | str | Path,
    *,
    name: str | None = None,
    fat83: bool = False,
    overwrite: bool = False,
    eject: bool = False,
    cancel: CancelToken = NEVER,
) -> DeliveryReceipt:
    """Copy a design onto a machine's volume and verify it.

    Parameters
    ----------
    design : path or bytes
        The machine file (EXP, DST...), or its bytes (then ``name`` is required).
    volume : FolderTransport or path
        The mounted volume.
    name : str, optional
        File name on the volume; default: the design's own name.
    fat83 : bool
        Make the name an 8.3 short name (unique on the volume).
    overwrite : bool
        Replace a file of the same name (atomically) instead of refusing.
    eject : bool
        Eject the volume after the verified write, where the platform allows.
    cancel : CancelToken
        Checked before anything is written.

    Raises
    ------
    DeliveryError
        Bad name or format, volume missing, full or read-only, the file
        already exists, or the read-back does not match.
    """
    transport = volume if isinstance(volume, FolderTransport) else FolderTransport(volume)
    if isinstance(design, bytes | bytearray):
        if not name:
            raise DeliveryError("A design given as bytes needs a file name.", "Pass name=...")
        data = bytes(design)
    else:
        source = Path(design)
        try:
            data = source.read_bytes()
        except FileNotFoundError as exc:
            raise DeliveryError(f"The design {source} does not exist.", "Check the path.") from exc
        except OSError as exc:
            raise DeliveryError(f"Cannot read the design {source}: {exc.strerror}.", "Check the file.") from exc
        name = name or source.name
    if not data:
        raise DeliveryError(f"The design {name} is empty.", "Export it again.")
    transport.check()
    if fat83:
        name = to_short_name(name, taken=transport.list_names())
    check_fat_name(name)
    suffix = Path(name).suffix.lower()
    if suffix not in MACHINE_FORMATS:
        raise DeliveryError(
            f"{name!r} is not a machine embroidery file (extension {suffix or 'missing'}).",
            f"Deliver one of: {', '.join(sorted(MACHINE_FORMATS))}.",
        )
    _refuse_existing(transport, name, overwrite)
    extra: list[tuple[str, bytes]] = []
    if not isinstance(design, bytes | bytearray) and suffix in COMPANIONS:
        companion = _companion(Path(design), COMPANIONS[suffix])
        if companion is not None:
            cname = str(Path(name).with_suffix(companion.suffix.upper() if name.isupper() else companion.suffix))
            check_fat_name(cname)
            _refuse_existing(transport, cname, overwrite)
            extra.append((cname, companion.read_bytes()))
    need = len(data) + sum(len(b) for _, b in extra)
    free = transport.free_bytes()
    if free < need + SPACE_MARGIN:
        raise DeliveryError(
            f"The volume {transport.root} is full: {free} bytes free, the design needs "
            f"{need} (plus {SPACE_MARGIN} to spare).",
            "Free space on the stick (delete old designs) or use another one; nothing was written.",
        )
    cancel.check()
    digest, path = _write_verified(transport, name, data)
    for k, (cname, cdata) in enumerate(extra):
        try:
            _write_verified(transport, cname, cdata)
        except (DeliveryError, OSError) as exc:
            # all or nothing: a design without the colours it was delivered with is removed too
            for written in [name, *(n for n, _ in extra[:k])]:
                transport.remove(written)
            reason = exc.message if isinstance(exc, DeliveryError) else str(exc)
            raise DeliveryError(
                f"{cname}, delivered with {name}, could not be written ({reason}); {name} was removed again.",
                "The stick may be full or failing: try another one.",
            ) from exc
    transport.sync()
    message = transport.eject() if eject else "not ejected (not requested)"
    return DeliveryReceipt(name, path, len(data), digest, message, tuple(n for n, _ in extra))


def _refuse_existing(transport: FolderTransport, name: str, overwrite: bool) -> None:
    """Refuse to write ``name`` where a file of that name is, unless overwriting was asked for."""
    if transport.exists(name) and not overwrite:
        raise DeliveryError(
            f"{name} already exists on {transport.root}.",
            "Give another name, or allow overwriting (--overwrite).",
        )


def _companion(design: Path, suffix: str) -> Path | None:
    """The file beside ``design`` with the same stem and ``suffix`` (any case), if any."""
    for cand in (design.with_suffix(suffix), design.with_suffix(suffix.upper())):
        if cand.is_file():
            return cand
    return None


def _write_verified(transport: FolderTransport, name: str, data: bytes) -> tuple[str, Path]:
    """Write ``name`` atomically, read it back and compare; returns (SHA-256, path)."""
    digest = hashlib.sha256(data).hexdigest()
    tmp = f"EF{secrets.token_hex(3).upper()}.TMP"
    path = transport.write_atomic(name, data, tmp)
    back = transport.read(name)
    if hashlib.sha256(back).hexdigest() != digest:
        transport.remove(name)
        raise DeliveryError(
            f"The copy of {name} on {transport.root} does not match the design "
            f"({len(back)} of {len(data)} bytes read back, SHA-256 differs); it was removed.",
            "The stick may be failing: try another one.",
        )
    return digest, path
