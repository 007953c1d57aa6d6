#!/usr/bin/env python3
"""Run one command in a throwaway QEMU VM whose kernel has vcan0, and exit with its exit code.

    python tests/socketcan/vm/run_in_vm.py [--prepare-only] [--timeout S] [--cwd DIR] [--out DIR] -- CMD...

The host's kernel has no CAN; the guest boots Debian's (TCG emulation, one vCPU, a microvm machine)
with a busybox initramfs (tests/socketcan/vm/init) that mounts the host's / read-only with a RAM
overlay on top, so CMD runs on the host's files, in DIR (default: here), with PATH, HOME, CI and
WMR_* passed through. Its output (stdout and stderr, on the guest's serial console) streams to our
stdout; its exit code comes back through a shared folder, and with --out DIR what it wrote to
$WMR_VM_OUT (that folder, read-write) is copied to DIR. What the VM needs is installed and cached
first (vm_image.py; the cache is .cache/socketcan-vm/, or $WMR_VM_CACHE).

Exit: CMD's code; 77 when the VM cannot be had or does not start (`SKIPPED: <reason>`: no qemu and
no way to install it, no kernel, boot timeout, no exit code written); 124 when CMD outlives
--timeout (qemu is killed: it never hangs).
"""

from __future__ import annotations

import argparse
import os
import re
import secrets
import select
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from vm_image import Unavailable, prepare, say

ROOT = Path(__file__).resolve().parents[3]
EXIT_SKIPPED = 77
EXIT_TIMEOUT = 124
MEMORY = "1536M"
PASSED_ENV = ("PATH", "HOME", "USER", "LOGNAME", "LANG", "LC_ALL", "TZ", "CI", "COLUMNS", "PYTEST_ADDOPTS")
HIDDEN_IN_GUEST = ("/tmp", "/run", "/proc", "/sys", "/dev")  # the guest mounts its own there


@dataclass
class Outcome:
    """How the boot went: the command started, finished, a deadline hit, the console before, rc."""

    started: bool
    finished: bool
    timed_out: bool
    boot_log: bytes
    rc: int | None


def cache_dir() -> Path:
    return Path(os.environ.get("WMR_VM_CACHE") or ROOT / ".cache" / "socketcan-vm")


def host_tsc_khz() -> int | None:
    """The host's TSC rate: under TCG the guest's TSC runs at it, and microvm has no timer to
    calibrate against (no HPET, no ACPI PM timer), so the guest is told (tsc_early_khz)."""
    try:
        log = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=10, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        log = ""
    for pattern in (r"Refined TSC clocksource calibration: ([\d.]+) MHz", r"tsc: Detected ([\d.]+) MHz"):
        found = re.findall(pattern, log)
        if found:
            return round(float(found[-1]) * 1000)
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        return None
    mhz = re.search(r"^cpu MHz\s*:\s*([\d.]+)", cpuinfo, re.MULTILINE)
    return round(float(mhz.group(1)) * 1000) if mhz else None


#: the job folder as the guest mounts it (init); its out/ is what --out copies back
GUEST_JOB = "/run/wmr-vm"


def guest_env(out: bool) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k in PASSED_ENV or k.startswith("WMR_")}
    env.pop("WMR_VM_OUT", None)
    if out:
        env["WMR_VM_OUT"] = f"{GUEST_JOB}/out"  # read-write, on the host: copied to --out at the end
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["TERM"] = os.environ.get("TERM", "dumb") if sys.stdout.isatty() else "dumb"
    return env


def write_job(job: Path, cwd: Path, cmd: list[str], begin: str, end: str, out: bool) -> None:
    """job.sh, run by the guest's init with the host's /bin/sh: the markers around CMD's output."""
    if out:
        (job / "out").mkdir()
    assignments = " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(guest_env(out).items()))
    (job / "job.sh").write_text(
        f"printf '%s\\n' {shlex.quote(begin)}\n"
        f"cd {shlex.quote(str(cwd))} && env -i {assignments} {shlex.join(cmd)}\n"
        "rc=$?\n"
        f"printf '%s\\n' {shlex.quote(end)}\n"
        "exit $rc\n",
        encoding="utf-8",
    )


def qemu_command(qemu: str, kernel: Path, initramfs: Path, job: Path) -> list[str]:
    append = "console=ttyS0 quiet loglevel=0 panic=-1 reboot=t rdinit=/init random.trust_cpu=on"
    khz = host_tsc_khz()
    if khz:
        append += f" tsc_early_khz={khz} tsc=reliable"
    job_path = str(job).replace(",", ",,")  # a comma in a -fsdev value is written twice
    return [
        qemu,
        "-M", "microvm", "-accel", "tcg", "-cpu", "max", "-smp", "1", "-m", MEMORY,
        "-nodefaults", "-no-user-config", "-display", "none", "-serial", "stdio", "-no-reboot",
        "-kernel", str(kernel), "-initrd", str(initramfs), "-append", append,
        "-fsdev", "local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap",
        "-device", "virtio-9p-device,fsdev=hostroot,mount_tag=hostroot",
        "-fsdev", f"local,id=wmrjob,path={job_path},security_model=none",
        "-device", "virtio-9p-device,fsdev=wmrjob,mount_tag=wmrjob",
    ]  # fmt: skip


def held_back(buf: bytes, marker: bytes) -> int:
    """How many bytes at buf's end may be the start of marker (kept until the next read)."""
    for n in range(min(len(buf), len(marker) - 1), 0, -1):
        if marker.startswith(buf[-n:]):
            return n
    return 0


def boot(
    argv: list[str], job: Path, begin: bytes, end: bytes, timeout: float, boot_timeout: float
) -> Outcome:
    """Run qemu; stream the console between the markers to our stdout; kill it at the deadlines."""
    out = sys.stdout.buffer
    started_at = time.monotonic()
    state, buf, log, timed_out, ended_at = "boot", b"", bytearray(), False, 0.0
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err)
        assert proc.stdout is not None
        try:
            while True:
                limit = started_at + (boot_timeout if state == "boot" else timeout)
                if state == "done":
                    limit = min(limit, ended_at + 15.0)  # the guest writes rc, then reboots
                remaining = limit - time.monotonic()
                if remaining <= 0:
                    timed_out = True
                    break
                ready, _, _ = select.select([proc.stdout], [], [], min(remaining, 1.0))
                if not ready:
                    continue
                chunk = os.read(proc.stdout.fileno(), 65536)
                if not chunk:
                    break  # qemu exited
                buf += chunk
                if state == "boot":
                    i = buf.find(begin)
                    if i < 0:
                        keep = held_back(buf, begin)
                        log += buf[: len(buf) - keep]
                        buf = buf[len(buf) - keep :]
                        continue
                    log += buf[:i]
                    buf = buf[i + len(begin) :]
                    state = "run"
                    say(f"guest up after {time.monotonic() - started_at:.1f} s")
                if state == "run":
                    i = buf.find(end)
                    emit = buf if i < 0 else buf[:i]
                    keep = held_back(emit, end) if i < 0 else 0
                    out.write(emit[: len(emit) - keep])
                    out.flush()
                    buf = emit[len(emit) - keep :]
                    if i >= 0:
                        state, buf, ended_at = "done", b"", time.monotonic()
                if state == "done":
                    buf = b""
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)
            err.seek(0)
            qemu_err = err.read()
    rc_file = job / "rc"
    rc_text = rc_file.read_text(encoding="utf-8").strip() if rc_file.exists() else ""
    rc = int(rc_text) if rc_text.isdigit() else None
    return Outcome(state != "boot", state == "done", timed_out, bytes(log) + qemu_err, rc)


def skipped(reason: str, reason_file: Path | None, log: bytes = b"") -> int:
    if log.strip():
        tail = log.decode(errors="replace").strip().splitlines()[-15:]
        say("console and qemu output before that:\n" + "\n".join(f"    {line}" for line in tail))
    print(f"SKIPPED: {reason}", flush=True)
    if reason_file is not None:
        reason_file.write_text(reason + "\n", encoding="utf-8")
    return EXIT_SKIPPED


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    own, cmd = (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--prepare-only", action="store_true", help="install and cache what the VM needs, exit")
    p.add_argument("--timeout", type=float, default=240.0, help="seconds for boot + CMD (qemu is killed)")
    p.add_argument("--boot-timeout", type=float, default=60.0, help="seconds until CMD starts")
    p.add_argument("--cwd", type=Path, default=Path.cwd(), help="CMD's working directory (default: here)")
    p.add_argument("--skip-reason-file", type=Path, help="also write the SKIPPED reason there")
    p.add_argument(
        "--out", type=Path, help="CMD writes files to $WMR_VM_OUT; they are copied here afterwards"
    )
    args = p.parse_args(own)
    if not cmd and not args.prepare_only:
        p.error("no command: run_in_vm.py [options] -- CMD ARGS...")
    cwd = args.cwd.resolve()
    if not cwd.is_dir():
        p.error(f"--cwd {cwd}: not a directory")
    if any(cwd == Path(h) or Path(h) in cwd.parents for h in HIDDEN_IN_GUEST):
        p.error(f"--cwd {cwd}: the guest has its own {', '.join(HIDDEN_IN_GUEST)}: use a folder elsewhere")
    args.cwd = cwd
    return args, cmd


def main(argv: list[str]) -> int:
    args, cmd = parse(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that qemu is killed (boot's finally)
    t0 = time.monotonic()
    try:
        kernel, initramfs = prepare(cache_dir())
    except (Unavailable, OSError) as e:
        return skipped(str(e), args.skip_reason_file)
    qemu = shutil.which("qemu-system-x86_64")
    if qemu is None:
        return skipped("no qemu-system-x86_64 on PATH", args.skip_reason_file)
    if args.prepare_only:
        say(f"ready in {time.monotonic() - t0:.1f} s ({kernel.parent})")
        return 0
    with tempfile.TemporaryDirectory(prefix="wmr-vm-job-") as tmp:
        job = Path(tmp)
        token = secrets.token_hex(8)
        begin, end = f"@@wmr-vm-begin-{token}@@", f"@@wmr-vm-end-{token}@@"
        write_job(job, args.cwd, cmd, begin, end, args.out is not None)
        say(f"booting ({MEMORY} RAM, TCG), then in {args.cwd}: {shlex.join(cmd)}")
        t1 = time.monotonic()
        try:
            outcome = boot(
                qemu_command(qemu, kernel, initramfs, job),
                job,
                (begin + "\n").encode(),
                (end + "\n").encode(),
                args.timeout,
                min(args.boot_timeout, args.timeout),
            )
        except OSError as e:
            return skipped(f"cannot run {qemu}: {e}", args.skip_reason_file)
        if args.out is not None:
            shutil.copytree(job / "out", args.out, dirs_exist_ok=True)
    log = outcome.boot_log
    if not outcome.started:
        boot_s = min(args.boot_timeout, args.timeout)
        why = f"did not boot within {boot_s:.0f} s" if outcome.timed_out else "stopped before the command"
        return skipped(f"the VM {why}", args.skip_reason_file, log)
    if outcome.rc is None and outcome.timed_out and not outcome.finished:
        say(f"the command did not finish within {args.timeout:.0f} s: qemu killed")
        return EXIT_TIMEOUT
    if outcome.rc is None:
        return skipped("the VM stopped before writing the command's exit code", args.skip_reason_file, log)
    say(f"exit {outcome.rc} after {time.monotonic() - t1:.1f} s in the VM")
    return outcome.rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
