"""Offline analysis of rosbag2 recordings of the rig: SSE and friends per limb and per
controller segment, tables, JSON/CSV and plots (no rclpy); its command line is
`maryland analyze` (`maryland_sim.cli.analyze`).

    maryland analyze BAG [BAG ...] --out DIR [--no-plots] [--json] [--recover]

It reads bags from this rig's recorder and from `ros2 bag record` (mcap or sqlite3). A bag whose
recorder was killed, or whose data is damaged, is an error saying what was found, unless
--recover is given: then what can be read is analysed and the warnings say what was lost.

For each limb i it aligns `/limb{i}/error` and `/limb{i}/command` by step index k, rebuilds the
per-step record (`metrics.LimbSeries`) and reports it with `metrics.limb_report`, the very
function the offline closed-loop runner reports with, so equal runs give equal numbers by
construction. Saturation is each command's own `saturated` flag.

What the simulator applied, not what was sent: a command the simulator rejects
(`loop.step.command_fault`: a wrong limb field, a non-finite voltage) is left out, as the
simulator leaves it out, and a voltage beyond +/- V_max enters the figures clipped (effort and
time saturated are those of the applied voltage), V_max being the bag's own (the controllers
write exactly +/- V_max on a saturated step) or the rig's default. Where the bag holds the
simulator's own record (run/applied_commands, maryland_msgs/AppliedCommands), the figures take
the voltage it applied at each step (clipped, or free-running an older command held, or 0 V),
and each segment says whose commands were applied (`applied_from`); commands of another
publisher than the limb's controller, or a recorded command that is not the one applied, are
warnings. A bag whose /run/status topic holds no message (the run was cut: the simulator
killed, the recording stopped early), and a free-running run whose commands were not all
fresh, are warnings.

Step bookkeeping per limb: a step recorded twice keeps its first message (in bag time order) and
is counted as a duplicate; an identical repeat (the lockstep simulator re-publishes a step it
waits on, and the nodes answer it identically) is a note, a repeat with other content a warning;
a step in [0, last step] with neither an error nor a command is missing; errors without a
command (and vice versa) are counted and left out of the figures, which cover the steps that
have both. The period T comes from the stamps (t_k = k T) unless given, and
t_k = k * T exactly as the runner computes it (stamps that stray from it are reported).

Modules, by job: `messages` (the topics, types and fields read; `AnalysisError`), `align`
(matching by step, bookkeeping, the period), `reconcile` (what the simulator applied and the
run's status), `load` (`load_bag`), `report` (the report as dataclasses, `analyze`), `outputs`
(tables, JSON, CSV) and `plots`.
"""

from maryland_sim.bags.analysis.align import LimbStats
from maryland_sim.bags.analysis.load import BagInfo, load_bag
from maryland_sim.bags.analysis.messages import (
    APPLIED_TYPE,
    COMMAND_TYPE,
    ERROR_TYPE,
    POINT_TYPE,
    STATUS_TYPE,
    AnalysisError,
    TopicNames,
)
from maryland_sim.bags.analysis.outputs import (
    format_bag,
    format_comparison,
    format_report,
    report_json,
    write_outputs,
)
from maryland_sim.bags.analysis.plots import plot
from maryland_sim.bags.analysis.reconcile import RunStatus
from maryland_sim.bags.analysis.report import (
    BagAnalysis,
    BagReport,
    Comparison,
    ComparisonRow,
    LimbReport,
    Report,
    SegmentReport,
    analyze,
    analyze_bag,
    bag_names,
    build_report,
    figure_values,
)
from maryland_sim.loop.metrics import limb_report

__all__ = ["APPLIED_TYPE", "COMMAND_TYPE", "ERROR_TYPE", "POINT_TYPE", "STATUS_TYPE",
           "AnalysisError", "BagAnalysis", "BagInfo", "BagReport", "Comparison",
           "ComparisonRow", "LimbReport", "LimbStats", "Report", "RunStatus", "SegmentReport",
           "TopicNames", "analyze", "analyze_bag", "bag_names", "build_report",
           "figure_values", "format_bag", "format_comparison", "format_report", "limb_report",
           "load_bag", "plot", "report_json", "write_outputs"]
