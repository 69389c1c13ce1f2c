"""Layout of the label table and the stop table of the compiled label search.

The compiled search (:func:`planner._kernels_search.label_search`) fills the two tables and
:mod:`planner.search` reads the chosen walk back from them; both import the layout from here,
so neither imports the other. The algorithm is described in the module docstring of
``planner/search.py``.

A label is one row of a float array (integers stored as floats), with the columns below. The
Python reference search (``engine="python"``) keeps a label as a list with the same first
columns, up to :data:`LABEL_STOP_HEAD`, where it holds the tuple of committed stops instead.

Committed stops form a persistent linked list: each row of the stop table points to the stop
committed before it on the same walk (or -1), so labels that share a prefix share its stops.
"""

from __future__ import annotations

__all__ = [
    "LABEL_NODE",
    "LABEL_TIME",
    "LABEL_DRAWN",
    "LABEL_SOC",
    "LABEL_CHARGER",
    "LABEL_CHARGER_POS",
    "LABEL_CHARGER_ARRIVAL",
    "LABEL_CHARGER_DEPARTURE",
    "LABEL_SLACK",
    "LABEL_PARENT",
    "LABEL_EDGE",
    "LABEL_DEPTH",
    "LABEL_STOP_HEAD",
    "LABEL_NEXT_AT_NODE",
    "LABEL_COLUMNS",
    "STOP_PARENT",
    "STOP_POS",
    "STOP_NODE",
    "STOP_ARRIVAL",
    "STOP_DEPARTURE",
    "STOP_COLUMNS",
    "COMPLETION_NONE",
    "COMPLETION_LABEL",
    "COMPLETION_TIME_TREE",
    "COMPLETION_ENERGY_TREE",
]

# ---------------------------------------------------------------------- label columns
LABEL_NODE = 0  # node index the label is at
LABEL_TIME = 1  # drive plus charging time so far [s]
LABEL_DRAWN = 2  # energy drawn so far, s_start - s + charged [Wh]
LABEL_SOC = 3  # state of charge at the node [Wh]
LABEL_CHARGER = 4  # node index of the deferred charger, the last one passed (-1: none yet)
LABEL_CHARGER_POS = 5  # walk position of the deferred charger (0 = origin)
LABEL_CHARGER_ARRIVAL = 6  # SoC on arriving at the deferred charger [Wh]
LABEL_CHARGER_DEPARTURE = 7  # departure SoC planned at the deferred charger [Wh]
LABEL_SLACK = 8  # most that could still be added there without meeting the cap since [Wh]
LABEL_PARENT = 9  # row of the label this one extends (-1 at the origin)
LABEL_EDGE = 10  # edge index from the parent's node to this one (-1 at the origin)
LABEL_DEPTH = 11  # walk position of the node (number of edges driven)
LABEL_STOP_HEAD = 12  # row of the last committed stop in the stop table (-1: none)
LABEL_NEXT_AT_NODE = 13  # next label at the same node (the per-node list of the dominance test)
LABEL_COLUMNS = 14

# ---------------------------------------------------------------------- stop columns
STOP_PARENT = 0  # row of the stop committed before this one on the walk (-1: none)
STOP_POS = 1  # walk position of the charger node
STOP_NODE = 2  # node index of the charger
STOP_ARRIVAL = 3  # SoC on arrival [Wh]
STOP_DEPARTURE = 4  # SoC on departure [Wh]
STOP_COLUMNS = 5

# ---------------------------------------------------------------------- completion kinds
# How the best route found ends: no route, at a label at the destination, or from a label
# along the no-charge tree of the time bound or of the energy bound.
COMPLETION_NONE = 0
COMPLETION_LABEL = 1
COMPLETION_TIME_TREE = 2
COMPLETION_ENERGY_TREE = 3
