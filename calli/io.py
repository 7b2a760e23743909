"""Files in and out: atomic writes, stdin/stdout, and reading glyph images of any kind."""

from __future__ import annotations

import io
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from calli.errors import InputError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
MAX_IMAGE_PX = 8192


def write_atomic(dest: str | Path, data: bytes | str, *, inputs: tuple = ()) -> None:
    """Write ``data`` to ``dest`` (or stdout for ``-``) via a temporary file and a rename.

    A crash or an error never leaves a partial file, and an input file is never overwritten.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    if str(dest) == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    dest = check_output(dest, inputs)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".part", dir=dest.parent)
    except OSError as e:
        raise InputError(f"{dest}: cannot write here ({e.strerror or e})") from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; a normal file respects the umask
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, dest)
    except OSError as e:  # a full disk, a folder that turned read-only: name the user's file
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"{dest}: cannot write ({e.strerror or e})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_output(dest: str | Path, inputs: tuple = ()) -> Path:
    """The output file ``dest``, checked as ``write_atomic`` will check it, before any work:
    its folder exists and is writable, it is no folder, and it is none of the inputs."""
    dest = Path(dest)
    if str(dest) == "-":
        return dest
    parent = dest.parent if str(dest.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{dest}: the folder {parent} does not exist")
    if dest.is_dir():
        raise InputError(f"{dest}: is a folder, expected a file name")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{dest}: the folder {parent} is not writable")
    for src in inputs:
        if str(src) != "-" and Path(src).exists() and dest.exists() and os.path.samefile(src, dest):
            raise InputError(f"{dest}: refusing to overwrite the input file")
    return dest


def read_image_bytes(data: bytes, name: str = "image") -> np.ndarray:
    """Decode any image Pillow reads to float grey in [0, 1], alpha composited on white."""
    from PIL import Image, UnidentifiedImageError

    if not data:
        raise InputError(f"{name}: the file is empty")
    try:
        # The size comes from the header, before anything is decoded: calli's own limit,
        # not Pillow's decompression-bomb check, decides.
        bomb_check, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
        try:
            img = Image.open(io.BytesIO(data))
        finally:
            Image.MAX_IMAGE_PIXELS = bomb_check
        if img.width > MAX_IMAGE_PX or img.height > MAX_IMAGE_PX:
            raise InputError(
                f"{name}: {img.width}×{img.height} px is larger than the {MAX_IMAGE_PX} px limit"
            )
        img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, EOFError):
        raise InputError(f"{name}: not an image, or a corrupt one") from None
    if img.mode in ("RGBA", "LA", "PA") or (img.mode == "P" and "transparency" in img.info):
        rgba = img.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        img = Image.alpha_composite(white, rgba)
    return np.asarray(img.convert("L"), dtype=np.float32) / 255.0


def read_image(source: str | Path) -> np.ndarray:
    """An image file, or image bytes on stdin for ``-``."""
    if str(source) == "-":
        return read_image_bytes(sys.stdin.buffer.read(), "stdin")
    path = Path(source)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, expected an image")
    return read_image_bytes(path.read_bytes(), str(path))


def png_bytes(img: np.ndarray) -> bytes:
    """uint8 grey (H, W) or RGB (H, W, 3) → PNG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()
