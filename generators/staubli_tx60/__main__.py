"""``python -m generators.staubli_tx60``: draw the TX60 figure (squares, tool path and joints nominal vs. locked)."""

import argparse
from pathlib import Path

from generators.staubli_tx60.lab.figure import figure

parser = argparse.ArgumentParser(prog="python -m generators.staubli_tx60",
                                 description="Draw the TX60 figure (squares, joints nominal vs. locked).")
parser.add_argument("--out", type=Path, default=Path("results/staubli_tx60"))
parser.add_argument("--joint", type=int, default=4, choices=range(1, 7), help="locked joint (1-6)")
parser.add_argument("--onset", type=float, default=0.2, help="lock instant, s")
cli = parser.parse_args()
print(figure(cli.out, joint=cli.joint - 1, onset_time=cli.onset))
