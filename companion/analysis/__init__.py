"""Post-flight analysis of field logs: replay every strategy, score it, draw and export it.

``replay`` re-runs every strategy x reference over a log's measurements exactly as the live loop
did; ``summary`` scores the replay with the paper's criteria; ``figures``, ``report`` and
``exports`` turn it into PNG figures, a self-contained HTML page and GeoJSON/KML/CSV files;
``importers`` (and ``readings_csv``) build a field log from other tools' logs; a continuous
log's readings are binned by travel and ``channel_fit`` fits its unknown channel with the
position; ``synthetic`` writes a realistic readings CSV for tests and benchmarks. Nothing here
prints.
"""

from companion.analysis.replay import EstimatorTrack, Replay, replay_log
from companion.analysis.summary import SummaryRow, format_summary, summarize

__all__ = ["EstimatorTrack", "Replay", "SummaryRow", "format_summary", "replay_log", "summarize"]
