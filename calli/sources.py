"""Where calli's data comes from: pinned Debian and npm packages, fetched once into a cache.

Below every stage: the benchmark builder, the training recipes and the font jobs all fetch their
fonts and stroke data through here. Downloads go to ``$CALLI_CACHE`` or ``~/.cache/calli``,
with the package's ordinary client (``apt-get download``, ``npm pack``), so nothing is fetched
from anywhere but the package registries.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

from calli.errors import CalliError

HW_PACKAGE, HW_VERSION = "hanzi-writer-data", "2.0.1"
EM_UNITS, ASCENDER = 1024, 900


@dataclass(frozen=True)
class FontSpec:
    package: str  # Debian package
    version: str  # pinned Debian version
    path: str  # font file inside the package
    family: str
    index: int = 0  # face inside a .ttc


FONTS: dict[str, FontSpec] = {
    "kaiti": FontSpec(
        "fonts-arphic-gkai00mp",
        "2.11-16",
        "usr/share/fonts/truetype/arphic-gkai00mp/gkai00mp.ttf",
        "AR PL KaitiM GB",
    ),
    "ukai": FontSpec(
        "fonts-arphic-ukai",
        "0.2.20080216.2-5",
        "usr/share/fonts/truetype/arphic/ukai.ttc",
        "AR PL UKai CN",
    ),
    # print faces: the learned segmentation also trains on them (labels registered onto them
    # from hanzi-writer-data, :mod:`calli.bench.train_seg`)
    "uming": FontSpec(
        "fonts-arphic-uming",
        "0.2.20080216.2-11",
        "usr/share/fonts/truetype/arphic/uming.ttc",
        "AR PL UMing CN",
    ),
    "noto-serif": FontSpec(
        "fonts-noto-cjk",
        "1:20220127+repack1-1",
        "usr/share/fonts/opentype/noto/NotoSerifCJK-Regular.ttc",
        "Noto Serif CJK SC",
        2,
    ),
    "noto-sans": FontSpec(
        "fonts-noto-cjk",
        "1:20220127+repack1-1",
        "usr/share/fonts/opentype/noto/NotoSansCJK-Regular.ttc",
        "Noto Sans CJK SC",
        2,
    ),
}


def cache_dir() -> Path:
    """Where downloads are kept: ``$CALLI_CACHE`` or ``~/.cache/calli``."""
    root = os.environ.get("CALLI_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "calli"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _run(cmd: list[str], cwd: Path, hint: str) -> str:
    """Run a client; a missing tool or a failure becomes one clear line."""
    try:
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=900)
    except FileNotFoundError:
        raise CalliError(f"`{cmd[0]}` is not installed; the builder needs it ({hint})") from None
    except subprocess.TimeoutExpired:
        raise CalliError(f"`{' '.join(cmd)}` took over 15 minutes ({hint})") from None
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
        last = lines[-1].strip() if lines else f"exit status {proc.returncode}"
        raise CalliError(f"`{' '.join(cmd)}` failed: {last} ({hint})")
    return proc.stdout


def ensure_deb(package: str, version: str) -> Path:
    """The unpacked files of a pinned Debian package, downloaded once with ``apt-get download``."""
    root = cache_dir() / "deb" / f"{package}_{version}"
    stamp = root / ".complete"
    if stamp.exists():
        return root
    debs = cache_dir() / "deb"
    debs.mkdir(parents=True, exist_ok=True)
    hint = "run `apt-get update` first, and check the network"
    _run(["apt-get", "download", f"{package}={version}"], debs, hint)
    deb = downloaded_deb(sorted(debs.glob(f"{package}_*.deb")), package, version)
    if deb is None:
        raise CalliError(f"apt-get download {package}={version} wrote no .deb into {debs}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{package}.", dir=debs))
    _run(["dpkg-deb", "-x", str(deb), str(tmp)], debs, "dpkg-deb comes with dpkg")
    shutil.rmtree(root, ignore_errors=True)
    tmp.rename(root)
    stamp.write_text(deb.name + "\n")
    return root


def downloaded_deb(found: list[Path], package: str, version: str) -> Path | None:
    """The file of ``found`` that ``apt-get download package=version`` wrote, or None: apt
    names it with the version's epoch URL-encoded (``fonts-noto-cjk_1%3a20220127…``)."""
    names = {f"{package}_{v}_" for v in (version.replace(":", "%3a"), version.split(":")[-1])}
    return next((d for d in found if any(d.name.startswith(n) for n in names)), None)


def ensure_npm(package: str, version: str) -> Path:
    """The ``package/`` folder of a pinned npm package, fetched once with ``npm pack``."""
    root = cache_dir() / "npm" / f"{package}-{version}"
    stamp = root / ".complete"
    if stamp.exists():
        return root / "package"
    dest = cache_dir() / "npm"
    dest.mkdir(parents=True, exist_ok=True)
    _run(["npm", "pack", f"{package}@{version}", "--silent"], dest, "check the network and npm")
    tgz = dest / f"{package.lstrip('@').replace('/', '-')}-{version}.tgz"
    if not tgz.exists():
        raise CalliError(f"npm pack {package}@{version} wrote no {tgz.name} into {dest}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{package}.", dir=dest))
    with tarfile.open(tgz, "r:gz") as tar:
        tar.extractall(tmp, filter="data")
    shutil.rmtree(root, ignore_errors=True)
    tmp.rename(root)
    stamp.write_text(tgz.name + "\n")
    return root / "package"


def font_key(name: str) -> str:
    """The key in :data:`FONTS` of a font named by key ("kaiti", "noto-serif"), family or
    Debian package, case-insensitive (a package of two faces names its first)."""
    key = name.strip().lower()
    for k, spec in FONTS.items():
        if key in (k, spec.family.lower(), spec.package):
            return k
    known = ", ".join(f"{k} ({s.family})" for k, s in FONTS.items())
    raise CalliError(f"unknown font {name!r}; known: {known}")


def font_spec(name: str) -> FontSpec:
    """A font of :data:`FONTS` by key, family or package name (:func:`font_key`)."""
    return FONTS[font_key(name)]


def ensure_font(name: str = "kaiti") -> Path:
    """The font file of a face of :data:`FONTS` ("kaiti": AR PL KaitiM GB, "ukai": AR PL UKai,
    and the print faces), fetched once."""
    spec = font_spec(name)
    path = ensure_deb(spec.package, spec.version) / spec.path
    if not path.is_file():
        raise CalliError(f"{spec.package} {spec.version} has no {spec.path}")
    return path


def hanzi_writer_dir() -> Path:
    """The folder of ``<char>.json`` files of hanzi-writer-data 2.0.1."""
    return ensure_npm(HW_PACKAGE, HW_VERSION)
