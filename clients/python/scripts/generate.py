#!/usr/bin/env python3
"""Generates the protobuf modules of the amod wire protocol.

Compiles ../../proto/amod/v1/*.proto (the repository's own files, the one
source of truth) with the protoc bundled in grpcio-tools into
src/amod/v1/*_pb2.py (+ .pyi type stubs). The generated files are
committed and never edited by hand: run this script after changing a
.proto file (`pip install grpcio-tools`, then `python scripts/generate.py`);
`python scripts/generate.py --check` fails when they are out of date.
"""

import argparse
import filecmp
import pathlib
import shutil
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
PACKAGE = HERE.parent
PROTO_ROOT = PACKAGE.parent.parent / "proto"
TARGET = PACKAGE / "src"
NAMES = ["common", "clock", "fleet", "control"]


def generate(out: pathlib.Path) -> None:
    from grpc_tools import protoc

    files = [f"amod/v1/{name}.proto" for name in NAMES]
    args = [
        "protoc",
        f"-I{PROTO_ROOT}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        *files,
    ]
    if protoc.main(args) != 0:
        sys.exit(f"protoc failed on {', '.join(files)}")


def outputs(root: pathlib.Path) -> list[pathlib.Path]:
    return sorted(
        p.relative_to(root)
        for p in (root / "amod" / "v1").glob("*_pb2.py*")
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare with the committed files instead of writing them",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fresh = pathlib.Path(tmp)
        generate(fresh)
        made = outputs(fresh)
        if args.check:
            stale = [
                str(p)
                for p in made
                if not (TARGET / p).exists() or not filecmp.cmp(fresh / p, TARGET / p, shallow=False)
            ]
            if stale:
                sys.exit(f"out of date (run scripts/generate.py): {', '.join(stale)}")
            print(f"generated code up to date ({len(made)} files)")
            return
        for p in made:
            shutil.copyfile(fresh / p, TARGET / p)
        print(f"wrote {len(made)} files into {TARGET / 'amod' / 'v1'}")


if __name__ == "__main__":
    main()
