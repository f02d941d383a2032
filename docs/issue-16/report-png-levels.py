"""CPU and size of a report's PNGs re-encoded at each zlib level (issue 16).

    python docs/issue-16/report-png-levels.py DIR

Decodes every PNG under DIR/figures and encodes it again with Pillow at levels 6
(Pillow's default, what matplotlib wrote before), 3, 2, 1 and 0: CPU seconds over all
the files and their total size. The pixels are the same at every level (lossless).
"""

import io
import sys
import time
from pathlib import Path

from PIL import Image


def main(folder: Path) -> None:
    files = sorted((folder / "figures").rglob("*.png"))
    images = [Image.open(f).convert("RGBA") for f in files]
    print(f"{len(files)} PNGs, {sum(f.stat().st_size for f in files) / 1e6:.2f} MB as written")
    for level in (6, 3, 2, 1, 0):
        cpu, size = time.process_time(), 0
        for image in images:
            buffer = io.BytesIO()
            image.save(buffer, format="png", compress_level=level)
            size += buffer.tell()
        print(f"level {level}: {time.process_time() - cpu:.3f} CPU-s, {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
