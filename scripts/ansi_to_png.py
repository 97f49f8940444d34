#!/usr/bin/env python3
"""Renders a terminal screen captured with its escapes (`tmux capture-pane -p -e`) to a PNG:
one monospace cell per character, SGR bold, reverse and the 16/256/true colours honoured.
Used for the README's picture of `onav top`: tests/top_tty.rs leaves the screen it read in
target/tmp/onav-top.ansi. Needs Pillow.

Usage: ansi_to_png.py SCREEN.ansi OUT.png [--cols 80] [--rows 24]
"""

import re
import sys

from PIL import Image, ImageDraw, ImageFont

FONT = "/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf"
BOLD = "/usr/share/fonts/truetype/dejavu/DejaVuSansMono-Bold.ttf"
BG, FG = (24, 26, 33), (216, 222, 233)
BASE16 = [
    (0, 0, 0), (205, 49, 49), (13, 188, 121), (229, 229, 16),
    (36, 114, 200), (188, 63, 188), (17, 168, 205), (229, 229, 229),
    (102, 102, 102), (241, 76, 76), (35, 209, 139), (245, 245, 67),
    (59, 142, 234), (214, 112, 214), (41, 184, 219), (255, 255, 255),
]


def colour256(n):
    if n < 16:
        return BASE16[n]
    if n < 232:
        n -= 16
        steps = [0, 95, 135, 175, 215, 255]
        return (steps[n // 36], steps[(n // 6) % 6], steps[n % 6])
    v = 8 + 10 * (n - 232)
    return (v, v, v)


def parse(text, cols, rows):
    """The screen as rows of (char, fg, bg, bold) cells."""
    grid = []
    state = {"fg": None, "bg": None, "bold": False, "reverse": False}
    for line in text.split("\n")[:rows]:
        cells = []
        for token in re.split(r"(\x1b\[[0-9;]*m)", line):
            if token.startswith("\x1b["):
                codes = [int(c) if c else 0 for c in token[2:-1].split(";")]
                i = 0
                while i < len(codes):
                    c = codes[i]
                    if c == 0:
                        state = {"fg": None, "bg": None, "bold": False, "reverse": False}
                    elif c == 1:
                        state["bold"] = True
                    elif c == 22:
                        state["bold"] = False
                    elif c == 7:
                        state["reverse"] = True
                    elif c == 27:
                        state["reverse"] = False
                    elif 30 <= c <= 37:
                        state["fg"] = BASE16[c - 30]
                    elif 90 <= c <= 97:
                        state["fg"] = BASE16[c - 90 + 8]
                    elif 40 <= c <= 47:
                        state["bg"] = BASE16[c - 40]
                    elif 100 <= c <= 107:
                        state["bg"] = BASE16[c - 100 + 8]
                    elif c == 39:
                        state["fg"] = None
                    elif c == 49:
                        state["bg"] = None
                    elif c in (38, 48) and i + 1 < len(codes):
                        if codes[i + 1] == 5 and i + 2 < len(codes):
                            value = colour256(codes[i + 2])
                            i += 2
                        elif codes[i + 1] == 2 and i + 4 < len(codes):
                            value = tuple(codes[i + 2 : i + 5])
                            i += 4
                        else:
                            value = None
                        state["fg" if c == 38 else "bg"] = value
                    i += 1
                continue
            for ch in token:
                fg, bg = state["fg"] or FG, state["bg"] or BG
                if state["reverse"]:
                    fg, bg = bg, fg
                cells.append((ch, fg, bg, state["bold"]))
        grid.append(cells[:cols])
    return grid


def main(argv):
    args = argv[1:]
    cols = int(args[args.index("--cols") + 1]) if "--cols" in args else 80
    rows = int(args[args.index("--rows") + 1]) if "--rows" in args else 24
    src, out = args[0], args[1]
    text = open(src, encoding="utf-8").read()
    font, bold = ImageFont.truetype(FONT, 15), ImageFont.truetype(BOLD, 15)
    left, top, right, bottom = font.getbbox("M")
    cw, ch = font.getlength("M"), 19
    pad = 12
    img = Image.new("RGB", (int(cw * cols) + 2 * pad, ch * rows + 2 * pad), BG)
    draw = ImageDraw.Draw(img)
    for y, cells in enumerate(parse(text, cols, rows)):
        for x, (c, fg, bg, is_bold) in enumerate(cells):
            px, py = pad + x * cw, pad + y * ch
            if bg != BG:
                draw.rectangle([px, py, px + cw, py + ch], fill=bg)
            if c != " ":
                draw.text((px, py + 1), c, font=bold if is_bold else font, fill=fg)
    img.save(out)


if __name__ == "__main__":
    main(sys.argv)
