"""Regenerate the Python code of the recording's protobuf messages.

    python -m sim.recording.proto.generate            # rewrite the committed files
    python -m sim.recording.proto.generate --out DIR  # write elsewhere (the reproducibility test)

Uses the protoc bundled with grpcio-tools (pinned in pyproject.toml), so the
output depends only on the .proto files and that version.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PROTO_DIR = Path(__file__).resolve().parent
PROTO_FILES = ("lockup_v1.proto",)


def generated_names() -> list[str]:
    """The files `generate` writes, relative to its output folder."""
    stems = [Path(p).stem for p in PROTO_FILES]
    return [f"{s}_pb2{ext}" for s in stems for ext in (".py", ".pyi")]


def generate(out_dir: Path = PROTO_DIR) -> list[Path]:
    """Run protoc on PROTO_FILES into `out_dir`; return the files written."""
    from grpc_tools import protoc

    out_dir.mkdir(parents=True, exist_ok=True)
    args = [
        "grpc_tools.protoc",
        f"-I{PROTO_DIR}",
        f"--python_out={out_dir}",
        f"--pyi_out={out_dir}",
        *(str(PROTO_DIR / p) for p in PROTO_FILES),
    ]
    rc = protoc.main(args)
    if rc != 0:
        raise RuntimeError(f"protoc failed with status {rc}")
    return [out_dir / n for n in generated_names()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=PROTO_DIR, help="output folder")
    args = parser.parse_args(argv)
    for path in generate(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
