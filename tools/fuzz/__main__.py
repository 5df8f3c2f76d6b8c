"""Coverage-guided fuzzing with atheris (libFuzzer for Python) of the targets in
:mod:`tools.fuzz.targets`, for minutes rather than the CI's bounded examples.

    python -m tools.fuzz wire|scenario|mock [--seconds 120] [--corpus DIR]

``make fuzz`` runs every target. A crash prints the input and the traceback and leaves the
input as ``crash-*`` in the working directory: ``python -m tools.fuzz TARGET crash-...``
runs it again. The scenario target starts from the shipped scenario files.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _one_input(target: str, targets):
    if target == "wire":
        return targets.wire_payload
    if target == "scenario":
        return targets.scenario_text

    import atheris

    def mock(data: bytes) -> None:
        fdp = atheris.FuzzedDataProvider(data)
        frames = []
        for _ in range(fdp.ConsumeIntInRange(1, 20)):
            kind = fdp.ConsumeIntInRange(0, len(targets.MOCK_MESSAGES) - 1)
            command = fdp.ConsumeIntInRange(-1, len(targets.COMMANDS) - 1)
            numbers = [fdp.ConsumeFloat() for _ in range(fdp.ConsumeIntInRange(1, 8))]
            frame = targets.pack_message(kind, numbers, command)
            if fdp.ConsumeBool():  # damage it: a byte changed, or junk after it
                junk = fdp.ConsumeBytes(fdp.ConsumeIntInRange(1, 16))
                at = fdp.ConsumeIntInRange(0, len(frame))
                frame = frame[:at] + junk + frame[at + len(junk) :]
            frames.append(frame)
        targets.mock_messages(frames)

    return mock


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.fuzz", description=__doc__)
    parser.add_argument("target", choices=["wire", "scenario", "mock"])
    parser.add_argument("--seconds", type=int, default=120, help="how long to fuzz")
    parser.add_argument("--corpus", type=Path, help="inputs to start from (and keep)")
    parser.add_argument("inputs", nargs="*", help="files to run once instead of fuzzing")
    args = parser.parse_args(argv)
    try:
        import atheris
    except ImportError:
        print("python -m tools.fuzz needs atheris: pip install atheris", file=sys.stderr)
        return 2
    import logging

    logging.disable(logging.WARNING)  # refusals are logged by the thousand
    with atheris.instrument_imports(include=["flightsw", "sitl", "tools.fuzz"]):
        from tools.fuzz import targets
    corpus = args.corpus
    if corpus is None and args.target == "scenario" and not args.inputs:
        corpus = Path(tempfile.mkdtemp(prefix="flightsw-fuzz-"))
        for toml in (ROOT / "configs" / "scenarios").glob("*.toml"):
            shutil.copy(toml, corpus)
    libfuzzer = [sys.argv[0], *args.inputs]
    if not args.inputs:
        libfuzzer += [f"-max_total_time={args.seconds}", "-rss_limit_mb=4096"]
        if corpus is not None:
            corpus.mkdir(parents=True, exist_ok=True)
            libfuzzer.append(str(corpus))
    atheris.Setup(libfuzzer, _one_input(args.target, targets))
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main())
