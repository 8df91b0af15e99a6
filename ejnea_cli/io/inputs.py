"""Reading an input file whole (a spec, a URDF): only a regular file, of bounded size.

A FIFO would block until someone writes into it, a device such as /dev/zero never ends;
a file larger than `MAX_INPUT_BYTES` is refused before it fills the memory.  Each case
is an OSError whose `strerror` says what is wrong, so that callers report it like a
missing or unreadable file."""
from __future__ import annotations

import errno
import os
import stat

from ..core.errors import echo

MAX_INPUT_BYTES = 64 * 2**20     # a spec or URDF file (documented in the README)
MAX_SAMPLES_BYTES = 256 * 2**20  # a samples file (CSV or MCAP): ~1.6 million 7-joint rows

_KINDS = ((stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


class NotARegularFile(OSError):
    """The input is not a regular file of bounded size."""


def read_input(path, limit=MAX_INPUT_BYTES, what="a spec or URDF file") -> bytes:
    """The bytes of the regular file `path`, at most `limit` of them."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)     # a FIFO: do not wait for a writer
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "a special file")
            raise NotARegularFile(errno.EINVAL, f"is {kind}, not a regular file", str(path))
        if os.fstat(fd).st_size > limit:
            raise NotARegularFile(errno.EFBIG, f"larger than {limit // 2**20} MB, the limit "
                                               f"for {what}", str(path))
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise NotARegularFile(errno.EFBIG, f"larger than {limit // 2**20} MB, the limit for "
                                           f"{what}", str(path))
    return data


def unreadable(e: Exception, shown, what) -> str:
    """What to say of a file named in a field (`shown`, `what` it should be, e.g. 'a URDF
    file') that reading raised `e` for (an OSError, or a ValueError for a bad path)."""
    if isinstance(e, IsADirectoryError):
        return f"{shown} is a directory, not {what}"
    if isinstance(e, FileNotFoundError):
        return f"no such file: {shown}"
    if isinstance(e, OSError):
        return f"cannot read {shown}: {e.strerror or e}"
    return f"cannot read {echo(str(shown))}: {e}"          # e.g. an embedded NUL
