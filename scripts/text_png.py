"""Render terminal text (stdin) as a PNG, for the screenshots in docs/: ``COLUMNS=80 colman ... | python
scripts/text_png.py docs/images/NAME.png``. Monospace (matplotlib's DejaVu Sans Mono, which has the box-drawing
characters rich uses), one cell per character, so what fits 80 columns in a terminal fits 80 cells here."""

from __future__ import annotations

import sys

import matplotlib.font_manager as fm
from PIL import Image, ImageDraw, ImageFont


def main() -> None:
    lines = sys.stdin.read().rstrip("\n").splitlines()
    columns = int(sys.argv[2]) if len(sys.argv) > 2 else max(80, max((len(x) for x in lines), default=0))
    font = ImageFont.truetype(fm.findfont("DejaVu Sans Mono"), 15)
    cell_w = font.getbbox("M")[2]
    cell_h = 18
    pad = 12
    img = Image.new("RGB", (2 * pad + cell_w * columns, 2 * pad + cell_h * len(lines)), (24, 26, 32))
    draw = ImageDraw.Draw(img)
    for i, line in enumerate(lines):
        for j, ch in enumerate(line):  # cell by cell: box-drawing glyphs line up whatever their advance width
            draw.text((pad + j * cell_w, pad + i * cell_h), ch, font=font, fill=(220, 223, 228))
    draw.rectangle([pad + columns * cell_w, 0, img.width, img.height], fill=(24, 26, 32))
    img.save(sys.argv[1])


if __name__ == "__main__":
    main()
