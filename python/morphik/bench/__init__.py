"""The paper's evaluation, batched over robots, one module per table:

- `sets`: the robot sets (held-out synthetic, real catalogue) as packed canonical chains;
- `pipeline`: targets, model / uniform seeds, errors, best-of-k, DLS, on many robots per C++ call;
- `table3`: best of 16, raw and after DLS (Table III); `table2`: the null-space spread (Table II);
- `timing`: the solver's stage times (Table V); `figure5`: per-robot bars (Figure 5);
- `report`: the paper's numbers and the markdown tables.

Everything runs on canonical chains (reach 1), so position errors are fractions of the reach.
"""
from .._threads import threads
from ..learn.checkpoint import load_model
from .figure5 import figure5
from .pipeline import best_of, dls_curve, model_seeds, packed_errors, random_targets, raw_score, uniform_seeds
from .report import PAPER_TABLES, display_command, markdown_table, paper_tables, paper_tables_path
from .sets import DOFS, RobotSet, heldout_set, real_set
from .table2 import (DISTINCT_THRESHOLD, SPEC_ORIENTATION, SPEC_POSITION, Table2Result, distinct_counts, table2,
                     table2_markdown)
from .table3 import DLS_COLUMNS, Table3Result, acceptance_lines, summarize, table3, table3_markdown
from .timing import PIPELINE_OPTIONS, timing, timing_markdown

__all__ = [
    "RobotSet", "heldout_set", "real_set", "load_model", "random_targets", "model_seeds", "uniform_seeds",
    "packed_errors", "raw_score", "best_of", "dls_curve", "summarize", "distinct_counts", "table3", "table2",
    "timing", "PAPER_TABLES", "paper_tables", "paper_tables_path", "markdown_table", "display_command", "figure5",
    "threads", "DOFS", "DLS_COLUMNS", "SPEC_POSITION", "SPEC_ORIENTATION", "DISTINCT_THRESHOLD", "Table2Result",
    "Table3Result", "table2_markdown", "table3_markdown", "acceptance_lines", "timing_markdown", "PIPELINE_OPTIONS",
]
