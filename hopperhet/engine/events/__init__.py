"""Event kinds, engine status codes and their names.

Every disk holds its one earliest predicted event: (time, kind, partner, partner's
collision counter at prediction).  A pair event is stale when the partner's counter has
moved on since; stale events are popped, counted and re-predicted (lazy invalidation).
"""

NONE = 0
PAIR = 1  # partner: other disk
WALL = 2  # partner: wall index
CORNER = 3  # partner: corner index
CELL = 4  # partner: direction 0 -x, 1 +x, 2 -y, 3 +y
OUTLET = 5  # the centre crosses the opening line downward
STALE = 6  # a popped pair event whose partner changed (counted, not executed)
REFLECT = 7  # outlet crossings that were reflected
EXIT = 8  # outlet crossings that left (and were re-inserted or queued)
INSERT = 9  # successful re-insertions
N_COUNTS = 10

NAMES = {
    PAIR: "pair", WALL: "wall", CORNER: "corner", CELL: "cell", OUTLET: "outlet",
    STALE: "stale", REFLECT: "reflected", EXIT: "exited", INSERT: "inserted",
}

# status codes written by the kernels (0 = fine)
OK = 0
ERR_CELL_OVERFLOW = 1
ERR_NAN = 2
ERR_NEGATIVE_TIME = 3
ERR_ZENO = 4
ERR_ESCAPED = 5
ERR_TREE = 6

STATUS_TEXT = {
    ERR_CELL_OVERFLOW: "a cell list overflowed its fixed capacity (a disk would have been lost)",
    ERR_NAN: "a predicted event time or a velocity became NaN",
    ERR_NEGATIVE_TIME: "an event was predicted before the current time",
    ERR_ZENO: "an endless series of zero-time events (inelastic collapse / resting-contact trap)",
    ERR_ESCAPED: "a disk left the domain through a wall",
    ERR_TREE: "the event calendar is inconsistent",
}
