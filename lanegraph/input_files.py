"""The one place that opens user-supplied input files: regular-file checks, strict text, strict JSON, images.

Every reader of a user's file (configs, camera.json, dataset.json, frames/labels/poses, lane-graph
files, maps, images) comes through here, so that hostile or broken input gives one
:class:`InputError` line naming the file (and line, field or byte) instead of a hang, a traceback or
a silently wrong value:

- only regular files are opened: a folder, a FIFO (opening one would block forever), a device, a
  socket, a symbolic-link loop or an unreadable file is refused, FIFOs and devices before opening;
- text is strict UTF-8 (a leading BOM is allowed) without NUL bytes, within a size limit
  (:data:`DOCUMENT_LIMIT_BYTES` for one-document files, :data:`BULK_LIMIT_BYTES` for line files
  and maps);
- JSON refuses duplicate keys, NaN/Infinity, numbers beyond a float's range (``1e999``) and
  nesting deeper than :data:`MAX_JSON_DEPTH`; JSON Lines split on ``"\\n"`` only (the JSON Lines
  spec; ``str.splitlines`` would also split inside strings, on U+2028 and the like);
- images are measured from their header before decoding, and refused above
  :data:`MAX_IMAGE_PIXELS` (a decompression bomb is a small file that decodes to gigabytes). Pillow's
  own limit is no guard: it is a global that libraries change (the nuScenes devkit sets 1.6e11).
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from lanegraph.errors import InputError

if TYPE_CHECKING:
    import numpy as np

#: Largest file read as one document (YAML config, camera.json, dataset.json, split files, checkpoint JSON).
DOCUMENT_LIMIT_BYTES = 64 * 2**20
#: Largest line file (JSON Lines of lane graphs, frames, labels; CSV poses) or map file; read whole into memory.
BULK_LIMIT_BYTES = 2**30
#: Deepest JSON nesting accepted (a lane-graph file nests 5 deep; a YAML config 3).
MAX_JSON_DEPTH = 64
#: Largest image accepted (width × height): 100 megapixels, ~10× a 4K frame.
MAX_IMAGE_PIXELS = 100_000_000

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str | None:
    """What a non-regular file is, in words (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    return next((word for test, word in _KINDS if test(mode)), "not a regular file")


def _a(what: str) -> str:
    """``what`` with its indefinite article ("a config file", "an image file")."""
    return f"{'an' if what[:1].lower() in 'aeiou' else 'a'} {what}"


def _os_error(path: str | os.PathLike, what: str, e: OSError) -> InputError:
    if isinstance(e, FileNotFoundError):
        broken = os.path.islink(path)
        return InputError(f"{path}: {what} not found" + (" (a symbolic link to nothing)" if broken else ""))
    if isinstance(e, NotADirectoryError):
        return InputError(f"{path}: {what} not found (a part of the path is not a folder)")
    if isinstance(e, PermissionError):
        return InputError(f"{path}: permission denied (cannot read the {what})")
    if e.errno == errno.ELOOP:
        return InputError(f"{path}: a symbolic link loop (too many levels of links), not {_a(what)}")
    return InputError(f"{path}: cannot read the {what} ({e.strerror or type(e).__name__})")


def check_regular_file(path: str | os.PathLike, what: str = "file") -> os.stat_result:
    """The file's stat if ``path`` is a regular file (links followed); else one InputError line saying what it is.

    ``what`` names the file in messages ("config file", "image file", …). Nothing is opened, so a
    FIFO is refused without blocking.
    """
    try:
        st = os.stat(path)
    except OSError as e:
        raise _os_error(path, what, e) from None
    except ValueError:  # an embedded NUL byte in the name
        raise InputError(f"{path!r}: not a usable file name") from None
    kind = _kind(st.st_mode)
    if kind is not None:
        raise InputError(f"{path}: {kind}, not {_a(what)}")
    return st


def _open_regular(path: str | os.PathLike, what: str) -> int:
    """A read-only descriptor of a regular file (checked before opening, and again on the open descriptor)."""
    check_regular_file(path, what)
    # O_NONBLOCK: should the path have become a FIFO since the check, opening it must still not block.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise _os_error(path, what, e) from None
    kind = _kind(os.fstat(fd).st_mode)
    if kind is not None:
        os.close(fd)
        raise InputError(f"{path}: {kind}, not {_a(what)}")
    return fd


def _limit_text(limit: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20)):
        if limit >= size:
            return f"{limit / size:g} {unit}"
    return f"{limit} bytes"


def read_bytes(path: str | os.PathLike, what: str = "file", limit: int | None = DOCUMENT_LIMIT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (None: no limit)."""
    fd = _open_regular(path, what)
    with os.fdopen(fd, "rb") as f:
        size = os.fstat(fd).st_size
        if limit is not None and size > limit:
            raise InputError(f"{path}: {size} bytes, more than the {_limit_text(limit)} {_a(what)} may have")
        try:
            data = f.read() if limit is None else f.read(limit + 1)  # + 1: a file that grew while read
        except OSError as e:
            raise _os_error(path, what, e) from None
    if limit is not None and len(data) > limit:
        raise InputError(f"{path}: more than the {_limit_text(limit)} {_a(what)} may have")
    return data


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def decode_text(data: bytes, source: str | os.PathLike) -> str:
    """Strict UTF-8 without NUL bytes (a leading BOM dropped); errors name the byte offset and its line."""
    nul = data.find(b"\0")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        if not 0 <= nul < e.start:  # else the NUL byte comes first and is the one named
            raise InputError(f"{source}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}, "
                             f"line {_line_of(data, e.start)})") from None
    if nul >= 0:
        raise InputError(f"{source}: binary data, not text (a NUL byte at offset {nul}, line {_line_of(data, nul)})")
    return text.removeprefix("\ufeff")


def read_text_file(path: str | os.PathLike, what: str = "file", limit: int | None = DOCUMENT_LIMIT_BYTES) -> str:
    """A regular file of at most ``limit`` bytes as strict UTF-8 text."""
    return decode_text(read_bytes(path, what, limit), path)


# ---------------------------------------------------------------------------- JSON
class _Refused:
    """Stands in for a number refused while parsing (NaN, Infinity, 1e999), so that the error can name its field."""

    def __init__(self, text: str, why: str) -> None:
        self.text, self.why = text, why


class _DuplicateKey(Exception):
    pass


def _pairs(pairs: list[tuple[str, object]]) -> dict:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise _DuplicateKey(key)
            seen.add(key)
    return obj


def _constant(word: str) -> _Refused:
    return _Refused(word, "is not a number JSON allows")


def _float(text: str) -> float | _Refused:
    value = float(text)
    return value if math.isfinite(value) else _Refused(text, "is beyond the range of a number (it overflows to infinity)")


def _int(text: str) -> int | _Refused:
    value = int(text)
    return value if abs(value) <= sys.float_info.max else _Refused(text, "is beyond the range of a number")


# A number that may overflow a float: an exponent of three digits or more, or 309 digits in a row.
_MAYBE_HUGE = re.compile(rb"[eE]\+?0*[1-9]\d\d|\d{309}")
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKET = bytes(range(256)).translate(None, b"[]{}")
_SQUARE = bytes.maketrans(b"{}", b"[]")


def json_depth_exceeds(raw: bytes, limit: int = MAX_JSON_DEPTH) -> bool:
    """Whether a valid JSON text nests deeper than ``limit`` (strings ignored); C-speed passes, one per level."""
    if raw.count(b"[") + raw.count(b"{") <= limit:
        return False
    if b"\\" in raw:  # escaped quotes: let a regex find where strings end
        raw = _STRING.sub(b"", raw)
    else:  # between an odd and the next even quote lies a string
        raw = b"".join(raw.split(b'"')[0::2])
    brackets = raw.translate(_SQUARE, _NOT_BRACKET)
    for _ in range(limit):
        if not brackets:
            return False
        brackets = brackets.replace(b"[]", b"")  # one level of innermost pairs per pass
    return bool(brackets)


def _find_refused(obj: object, where: str = "") -> tuple[str, _Refused] | None:
    """(field path such as ``K[0][0]``, the stand-in) of the first refused number in a parsed document."""
    if isinstance(obj, _Refused):
        return where or "value", obj
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        found = _find_refused(value, f"{where}.{key}" if isinstance(key, str) and where else
                              key if isinstance(key, str) else f"{where}[{key}]")
        if found:
            return found
    return None


def parse_json(text: str, source: str, one_line: bool = False) -> object:
    """``json.loads`` that refuses what :mod:`json` lets through, each as one line naming ``source``.

    Refused: malformed JSON (with its line and column; ``one_line``: the column only, ``source``
    naming the line), duplicate keys (naming the key), NaN/Infinity and numbers beyond a float's
    range (naming the field), nesting deeper than :data:`MAX_JSON_DEPTH`.
    """
    raw = text.encode("utf-8", "surrogatepass")
    huge = _MAYBE_HUGE.search(raw) is not None  # only then a Python call per number: no cost for ordinary files
    try:
        obj = json.loads(text, object_pairs_hook=_pairs, parse_constant=_constant,
                         parse_float=_float if huge else None, parse_int=_int if huge else None)
    except _DuplicateKey as e:
        raise InputError(f"{source}: duplicate key {e.args[0]!r}") from None
    except json.JSONDecodeError as e:
        at = f"column {e.colno}" if one_line else f"line {e.lineno}, column {e.colno}"
        raise InputError(f"{source}: malformed JSON at {at}: {e.msg}") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested deeper than {MAX_JSON_DEPTH} levels") from None
    except ValueError as e:  # e.g. an integer of more digits than Python converts
        raise InputError(f"{source}: malformed JSON ({str(e).splitlines()[0][:120]})") from None
    if json_depth_exceeds(raw):
        raise InputError(f"{source}: JSON nested deeper than {MAX_JSON_DEPTH} levels")
    if huge or "NaN" in text or "Infinity" in text:  # a refused number may be among them: find its field
        found = _find_refused(obj)
        if found:
            field, bad = found
            word = bad.text if len(bad.text) <= 24 else f"{bad.text[:20]}…"
            raise InputError(f"{source}: {field}: {word} {bad.why}")
    return obj


def read_json_file(path: str | os.PathLike, what: str = "file", limit: int | None = DOCUMENT_LIMIT_BYTES) -> object:
    """One JSON document from a regular file of at most ``limit`` bytes (see :func:`parse_json`)."""
    return parse_json(read_text_file(path, what, limit), str(path))


def read_jsonl_file(path: str | os.PathLike, what: str = "file",
                    limit: int | None = BULK_LIMIT_BYTES) -> list[tuple[int, object]]:
    """JSON Lines → [(line number, object)]; lines split on "\\n" only (a trailing "\\r" dropped), blank lines skipped."""
    path = Path(path)
    text = read_text_file(path, what, limit)
    out = []
    for n, line in enumerate(text.split("\n"), start=1):
        line = line.removesuffix("\r")
        if line.strip(" \t\r"):  # JSON's whitespace only: U+2028 and the like are not blank
            out.append((n, parse_json(line, f"{path}:{n}", one_line=True)))
    return out


# ---------------------------------------------------------------------------- images
def _check_pixels(path: str | os.PathLike, width: int, height: int) -> None:
    if width <= 0 or height <= 0:
        raise InputError(f"{path}: not a readable image (its header says {width}x{height} pixels)")
    if width * height > MAX_IMAGE_PIXELS:
        raise InputError(f"{path}: image is {width}x{height} ({width * height / 1e6:.0f} megapixels), more than the "
                         f"{MAX_IMAGE_PIXELS / 1e6:.0f} megapixels accepted")


def _header_size(f, path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) from an image's header, read lazily by Pillow (nothing decoded)."""
    from PIL import (  # Pillow: installed with torchvision and matplotlib
        Image,
        UnidentifiedImageError,
    )

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # our own limit decides
            with Image.open(f) as img:
                size = img.size
    except Image.DecompressionBombError as e:  # beyond twice Pillow's limit: Pillow refuses before we can measure
        found = re.search(r"\((\d+) pixels\)", str(e))
        pixels = f"{int(found.group(1))} pixels ({int(found.group(1)) / 1e6:.0f} megapixels)" if found else "too many pixels"
        raise InputError(f"{path}: image of {pixels}, more than the {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels accepted") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):  # Pillow's plugins raise all of these
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)") from None
    _check_pixels(path, *size)
    return size


def image_size(path: str | os.PathLike, what: str = "image file") -> tuple[int, int]:
    """(width, height) of an image file from its header alone (fast); refused above :data:`MAX_IMAGE_PIXELS`."""
    with os.fdopen(_open_regular(path, what), "rb") as f:
        return _header_size(f, path)


def read_image_bgr(path: str | os.PathLike, what: str = "image file",
                   limit: int | None = BULK_LIMIT_BYTES) -> np.ndarray:
    """An image file as (H, W, 3) uint8 BGR (as ``cv2.imread``), its size checked from the header before decoding."""
    import io

    import cv2
    import numpy as np

    data = read_bytes(path, what, limit)
    _header_size(io.BytesIO(data), path)  # the same bytes that are decoded: no window for a swapped file
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)")
    return img


def check_video_frame_size(path: str | os.PathLike, width: float, height: float) -> None:
    """A video's frame size (from its container) within :data:`MAX_IMAGE_PIXELS`, before any frame is decoded."""
    if width > 0 and height > 0:
        _check_pixels(path, int(width), int(height))
