"""The command line of the atheris targets: `--replay PATH...` runs every input once outside
libFuzzer, which ends the process without Python's exit hooks (`make fuzz-coverage` measures
line coverage this way); anything else goes to atheris."""

import os
import sys


def replay(one, paths) -> int:
    """Every file (or every file in each folder) once."""
    n = 0
    for p in paths:
        files = sorted(os.path.join(p, f) for f in os.listdir(p)) if os.path.isdir(p) else [p]
        for f in files:
            with open(f, "rb") as fh:
                one(fh.read())
            n += 1
    print(f"replayed {n} inputs")
    return 0


def main(one) -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--replay":
        sys.exit(replay(one, sys.argv[2:]))
    import atheris
    atheris.Setup(sys.argv, one)
    atheris.Fuzz()
