"""Bounded file reads: a large limit costs nothing on a small file (a board with little memory)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from wmr.runtime.boundedio import InputFileError, read_bytes


def test_a_small_file_under_a_huge_limit_reads_in_little_memory(tmp_path: Path) -> None:
    """A read of n bytes allocates n first: asking for the limit (64 GiB) failed in a 1.5 GiB VM."""
    small = tmp_path / "small.bin"
    small.write_bytes(b"MAGIC" + bytes(range(256)) * 1000)
    code = textwrap.dedent(f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))  # 1 GiB of address space
        from wmr.runtime.boundedio import read_bytes
        data = read_bytes(__import__("pathlib").Path({str(small)!r}), 64 << 30, "test file", magic=b"MAGIC")
        print(len(data))
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == small.stat().st_size


def test_the_limit_still_holds(tmp_path: Path) -> None:
    big = tmp_path / "big.bin"
    big.write_bytes(b"x" * 5000)
    assert read_bytes(big, 5000, "test file") == b"x" * 5000
    with pytest.raises(InputFileError, match="larger than"):
        read_bytes(big, 4999, "test file")
