"""The per-agent tables' final-loss column (issue 20 item 1)."""

import math
from collections import namedtuple

from benchmark import names
from reports.pages import AGENT_COLUMNS, AGENT_WIDTHS, loss_cell

Row = namedtuple("Row", [names.M_FINAL_TRAIN_LOSS, names.M_FINAL_HELDOUT_LOSS, names.M_LOSS_FLATTENED])


def test_loss_cell_shows_the_held_out_loss_first_and_the_judgement():
    assert loss_cell(Row(0.4412, math.nan, 1.0)) == "0.441 flat"
    assert loss_cell(Row(0.4412, 0.61, 0.0)) == "0.61 (h) falling"
    assert loss_cell(Row(0.4412, math.nan, math.nan)) == "0.441"  # too short a curve to judge
    assert loss_cell(Row(math.nan, math.nan, math.nan)) == ""  # recorded before these metrics existed
    assert len(AGENT_COLUMNS) == len(AGENT_WIDTHS) and AGENT_COLUMNS[-1] == "final loss"
