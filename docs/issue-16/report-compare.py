"""Compare a re-rendered study folder with a reference one (issue 16).

    python docs/issue-16/report-compare.py DIR REFERENCE

Every CSV and report.md of REFERENCE must be byte-identical in DIR; every PNG must
decode to the same pixels (its bytes may differ: the zlib level). Prints the files that
differ and a count; exit 1 if any does.
"""

import filecmp
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def main(folder: Path, reference: Path) -> int:
    names = sorted(
        p.relative_to(reference)
        for p in reference.rglob("*")
        if p.suffix in (".csv", ".png", ".md")
    )
    bad = same = 0
    for name in names:
        a, b = reference / name, folder / name
        if not b.is_file():
            print(f"missing: {name}")
            bad += 1
        elif filecmp.cmp(a, b, shallow=False):
            same += 1
        elif a.suffix == ".png" and np.array_equal(
            np.asarray(Image.open(a)), np.asarray(Image.open(b))
        ):
            continue
        else:
            print(f"differs: {name}")
            bad += 1
    print(
        f"{len(names)} files: {bad} differ, {same} byte-identical, "
        f"{len(names) - bad - same} PNGs pixel-identical (other bytes)"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
