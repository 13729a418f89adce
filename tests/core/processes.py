"""Process state from Linux's /proc, for the tests that stop workers and forked children."""


def alive(pid: int) -> bool:
    """Running: not ended, and not a zombie waiting to be reaped."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
