"""What the SocketCAN test VM boots, made once and cached: host packages, kernel, initramfs.

`prepare(cache)` installs what is missing (qemu-system-x86, busybox-static, can-utils, iproute2, with
apt-get, --no-install-recommends), fetches Debian's kernel package (linux-image-<version>-amd64, the
one linux-image-amd64 depends on: it has CAN, vcan and 9p as modules) with `apt-get download`, keeps
its kernel (decompressed) and the modules the guest loads (`kernel/`), and builds `initramfs.cpio.gz` (tests/
socketcan/vm/init, a static busybox, those modules). Each step is skipped when its result is there.
Anything that cannot be had raises `Unavailable` (the runner's SKIPPED).
"""

from __future__ import annotations

import fcntl
import gzip
import hashlib
import lzma
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
INIT = HERE / "init"
PACKAGES = {  # Debian package -> a file it installs that the VM needs
    "qemu-system-x86": "/usr/bin/qemu-system-x86_64",
    "busybox-static": "/bin/busybox",
    "can-utils": "/usr/bin/candump",
    "iproute2": "/sbin/ip",
}
#: Modules the guest loads (with their dependencies, found in each module's .modinfo).
MODULES = ("virtio_mmio", "9pnet_virtio", "9p", "overlay", "can_raw", "can_bcm", "vcan", "sch_tbf")
APT_TIMEOUT_S = 600.0


class Unavailable(Exception):
    """The VM cannot be had here; the message says why."""


def say(msg: str) -> None:
    print(f"socketcan-vm: {msg}", file=sys.stderr, flush=True)


def run(cmd: list[str], timeout: float = 60.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    try:
        return subprocess.run(
            cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        raise Unavailable(f"`{' '.join(cmd)}`: {e}") from e


def checked(cmd: list[str], timeout: float = 60.0, cwd: Path | None = None) -> str:
    r = run(cmd, timeout, cwd)
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
        raise Unavailable(f"`{' '.join(cmd)}` exited {r.returncode}: {' / '.join(tail)}")
    return r.stdout


class Apt:
    """apt-get as root (or through `sudo -n`), `apt-get update` at most once."""

    def __init__(self) -> None:
        self.updated = False
        self.prefix = [] if os.geteuid() == 0 else ["sudo", "-n"]

    def update(self) -> None:
        if not self.updated:
            say("apt-get update")
            checked([*self.prefix, "apt-get", "update", "-qq"], APT_TIMEOUT_S)
            self.updated = True

    def install(self, packages: list[str]) -> None:
        if shutil.which("apt-get") is None:
            raise Unavailable(f"{', '.join(packages)} missing and no apt-get to install them")
        self.update()
        say(f"installing {' '.join(packages)}")
        args = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *packages]
        checked([*self.prefix, *args], APT_TIMEOUT_S)


def missing_packages() -> list[str]:
    def installed(pkg: str) -> bool:
        if shutil.which("dpkg-query") is None:
            return Path(PACKAGES[pkg]).exists()
        r = run(["dpkg-query", "-W", "-f=${Status}", pkg])
        return r.returncode == 0 and r.stdout.endswith(" installed")

    return [pkg for pkg in PACKAGES if not installed(pkg)]


def kernel_package(apt: Apt) -> str:
    """linux-image-<version>-amd64, the package linux-image-amd64 depends on."""
    for attempt in (1, 2):
        r = run(["apt-cache", "depends", "--important", "linux-image-amd64"])
        for line in r.stdout.splitlines():
            name = line.strip().removeprefix("Depends:").strip()
            if line.strip().startswith("Depends:") and name.startswith("linux-image-"):
                return name
        if attempt == 1:
            apt.update()  # no package lists yet
    raise Unavailable("apt-cache does not know linux-image-amd64")


def modinfo(ko: bytes) -> dict[str, str]:
    """The key=value strings of an ELF64 module's .modinfo section."""
    shoff = struct.unpack_from("<Q", ko, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", ko, 0x3A)
    sections = [struct.unpack_from("<IIQQQQ", ko, shoff + i * shentsize) for i in range(shnum)]
    names_at = sections[shstrndx][4]
    for name, _type, _flags, _addr, offset, size in sections:
        start = names_at + name
        if ko[start : ko.index(b"\0", start)] == b".modinfo":
            pairs = (
                s.decode(errors="replace").partition("=") for s in ko[offset : offset + size].split(b"\0")
            )
            return {k: v for k, _, v in pairs if k}
    return {}


def module_name(path: Path) -> str:
    return path.name.split(".ko")[0].replace("-", "_")


def read_module(path: Path) -> bytes:
    data = path.read_bytes()
    return lzma.decompress(data) if path.name.endswith(".ko.xz") else data  # busybox insmod: no xz


def copy_modules(tree: Path, dest: Path) -> None:
    """MODULES and what they depend on, decompressed, as dest/NN-name.ko in loading order."""
    index = {module_name(p): p for p in tree.rglob("*.ko*") if p.name.endswith((".ko", ".ko.xz"))}
    order: list[str] = []
    blobs: dict[str, bytes] = {}

    def visit(name: str) -> None:
        if name in blobs:
            return
        if name not in index:
            raise Unavailable(f"the kernel package has no module {name}")
        blobs[name] = read_module(index[name])
        for dep in filter(None, modinfo(blobs[name]).get("depends", "").split(",")):
            visit(dep.replace("-", "_"))
        order.append(name)

    for name in MODULES:
        visit(name)
    dest.mkdir(parents=True)
    for i, name in enumerate(order):
        (dest / f"{i:02d}-{name}.ko").write_bytes(blobs[name])


def uncompressed(bzimage: bytes) -> bytes | None:
    """The ELF vmlinux inside a bzImage (xz or gzip payload), or None.

    QEMU boots it through its PVH entry point; under TCG that saves the ~3 s the kernel takes to
    decompress itself."""
    setup = ((bzimage[0x1F1] or 4) + 1) * 512
    offset, length = struct.unpack_from("<II", bzimage, 0x248)  # boot protocol: payload_offset, _length
    payload = bzimage[setup + offset : setup + offset + length]
    try:
        if payload.startswith(b"\xfd7zXZ\0"):
            elf = lzma.LZMADecompressor().decompress(payload)
        elif payload.startswith(b"\x1f\x8b"):
            elf = gzip.decompress(payload)
        else:
            return None
    except (lzma.LZMAError, OSError, EOFError):
        return None
    return elf if elf.startswith(b"\x7fELF") else None


def fetch_kernel(cache: Path, apt: Apt) -> None:
    """cache/kernel/{vmlinux,modules/,release}: from the kernel package, not installed on the host."""
    for tool in ("apt-get", "apt-cache", "dpkg-deb"):
        if shutil.which(tool) is None:
            raise Unavailable(f"no {tool}: the guest kernel comes from a Debian package")
    package = kernel_package(apt)
    say(f"downloading {package} (about 70 MB; unpacked in a temporary folder)")
    with tempfile.TemporaryDirectory(dir=cache, prefix="tmp-") as tmp:
        work = Path(tmp)
        os.chmod(work, 0o755)  # apt-get download runs as _apt when it can read the folder
        checked(["apt-get", "download", "-qq", package], APT_TIMEOUT_S, cwd=work)
        debs = list(work.glob("*.deb"))
        if not debs:
            raise Unavailable(f"apt-get download {package} left no .deb")
        checked(["dpkg-deb", "-x", str(debs[0]), str(work / "root")], 300.0)
        vmlinuz = sorted((work / "root" / "boot").glob("vmlinuz-*"))
        releases = sorted((work / "root" / "lib" / "modules").iterdir())
        if not vmlinuz or not releases:
            raise Unavailable(f"{package} has no vmlinuz or no modules")
        staged = work / "kernel"
        copy_modules(releases[0], staged / "modules")
        bzimage = vmlinuz[0].read_bytes()
        elf = uncompressed(bzimage)
        (staged / ("vmlinux" if elf else "vmlinuz")).write_bytes(elf or bzimage)
        (staged / "release").write_text(releases[0].name + "\n", encoding="utf-8")
        (staged / "modules.list").write_text(" ".join(MODULES) + "\n", encoding="utf-8")
        staged.rename(cache / "kernel")


def kernel_cached(cache: Path) -> bool:
    """The cached kernel is there, with the modules MODULES names (else it is fetched again)."""
    listed = cache / "kernel" / "modules.list"
    if listed.exists() and listed.read_text(encoding="utf-8").split() == list(MODULES):
        return True
    if (cache / "kernel").exists():
        shutil.rmtree(cache / "kernel")
    return False


def cpio_newc(entries: list[tuple[str, int, bytes, int]]) -> bytes:
    """A newc archive of (name, mode, data, rdev) entries; rdev: (major << 8) | minor."""
    out = bytearray()
    for ino, (name, mode, data, rdev) in enumerate([*entries, ("TRAILER!!!", 0, b"", 0)], 1):
        raw = name.encode() + b"\0"
        fields = (ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev >> 8, rdev & 0xFF, len(raw), 0)
        out += b"070701" + b"".join(b"%08X" % f for f in fields) + raw
        out += b"\0" * (-len(out) % 4) + data
        out += b"\0" * (-len(out) % 4)
    return bytes(out)


def build_initramfs(cache: Path) -> Path:
    """cache/initramfs.cpio.gz, rebuilt when the init, busybox or the modules change."""
    busybox = Path(PACKAGES["busybox-static"]).read_bytes()
    modules = sorted((cache / "kernel" / "modules").iterdir())
    files = [("init", 0o100755, INIT.read_bytes(), 0), ("bin/busybox", 0o100755, busybox, 0)]
    files += [(f"lib/modules/{m.name}", 0o100644, m.read_bytes(), 0) for m in modules]
    digest = hashlib.sha256(b"".join(name.encode() + data for name, _, data, _ in files)).hexdigest()
    image, stamp = cache / "initramfs.cpio.gz", cache / "initramfs.sha256"
    if image.exists() and stamp.exists() and stamp.read_text(encoding="utf-8").strip() == digest:
        return image
    say("building the initramfs")
    dirs = ["bin", "dev", "proc", "sys", "lib", "lib/modules", "newroot"]
    entries = [(d, 0o040755, b"", 0) for d in dirs] + [("dev/console", 0o020600, b"", (5 << 8) | 1)]
    tmp = image.with_suffix(".tmp")
    tmp.write_bytes(gzip.compress(cpio_newc(entries + files), compresslevel=6))
    tmp.rename(image)
    stamp.write_text(digest + "\n", encoding="utf-8")
    return image


@contextmanager
def locked(cache: Path) -> Iterator[None]:
    """One prepare at a time per cache folder (two runs may start together)."""
    deadline = time.monotonic() + APT_TIMEOUT_S
    with open(cache / "lock", "w", encoding="utf-8") as f:
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise Unavailable(f"{cache}/lock is held by another run") from None
                time.sleep(0.5)
        yield


def prepare(cache: Path) -> tuple[Path, Path]:
    """(kernel image, initramfs), installing and fetching what is missing."""
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise Unavailable(f"cannot create the cache folder {cache}: {e.strerror}") from e
    apt = Apt()
    with locked(cache):
        missing = missing_packages()
        if missing:
            apt.install(missing)
        if not kernel_cached(cache):
            fetch_kernel(cache, apt)
        initramfs = build_initramfs(cache)
    kernel = cache / "kernel" / "vmlinux"
    return kernel if kernel.exists() else kernel.with_name("vmlinuz"), initramfs
