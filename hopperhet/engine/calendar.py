"""The event calendar: a tournament tree over every disk's next event time.

tree[P + i] = i and tree_t[P + i] = ev_time[i] are the leaves (P: the disk capacity, a power of two >= N;
leaves past N hold -1 at +inf); node k holds the earlier of its children, ties going to the
disk of lower identity (``rank``, the files' index: the place itself until the engine sorts the
disks, so the order in memory never decides between simultaneous events), so tree[1] is the
disk whose event comes next.  Invariant: every node is
the winner of its two children (restored along one path by ``tree_update`` after a disk's
prediction changes, or by ``tree_update_winner`` for the disk just popped; rebuilt bottom-up by
``settle`` at each synchronisation).
"""
from types import SimpleNamespace

import taichi as ti


def build(e) -> SimpleNamespace:
    """settle(k), tree_update(i) and tree_update_winner(i) over engine ``e``'s tree."""
    P = e.P
    LEVELS = P.bit_length() - 1  # P = 2**LEVELS leaves below the root
    tree, tree_t, ev_time, rank = e.tree, e.tree_t, e.ev_time, e.rank

    @ti.func
    def lower(a, b):
        """Disk a before disk b at equal times: the lower identity.  A branch taken only at a
        tie (rare, and then predictable), so the ranks stay off the path of every other step."""
        first = a < b
        if a >= 0 and b >= 0:
            first = rank[a] < rank[b]
        return first

    @ti.func
    def winner(a, ta, b, tb):
        """(disk, time) of the earlier of children a (left) and b (right): ties to the lower
        identity, an empty leaf (-1) never wins."""
        # selects, not a branch: which child wins is a coin toss the branch predictor loses
        b_first = False
        if tb == ta:
            b_first = lower(b, a)
        take_b = (b >= 0) & ((a < 0) | (tb < ta) | b_first)
        return ti.select(take_b, b, a), ti.select(take_b, tb, ta)

    @ti.func
    def settle(k):
        """Node k takes the earlier of its children."""
        w, tw = winner(tree[2 * k], tree_t[2 * k], tree[2 * k + 1], tree_t[2 * k + 1])
        tree[k] = w
        tree_t[k] = tw

    @ti.func
    def step(k, w, tw):
        """(parent of node k, its winner, its time) from node k's winner (w, tw), carried in registers,
        and k's sibling.  Only integer selects (the time is read back from the child that won), no
        branch on who wins: a double select compiles to a branch, which loses half the time here."""
        s = k ^ 1
        sw = tree[s]
        st = tree_t[s]
        sib_first = False  # at a tie: the sibling's disk before k's, or k's before the sibling's
        own_first = False
        if st == tw:
            sib_first = lower(sw, w)
            own_first = not sib_first  # where this differs from lower(w, sw), an empty leaf decides
        # the winner's rule with k as the left child (the sibling is b) and as the right one (k is b)
        sib_if_left = (sw >= 0) & ((w < 0) | (st < tw) | sib_first)
        own_if_right = (w >= 0) & ((sw < 0) | (tw < st) | own_first)
        take_sib = ti.select((k & 1) == 0, sib_if_left, own_if_right == 0)
        return k >> 1, ti.select(take_sib, sw, w), tree_t[ti.select(take_sib, s, k)]

    @ti.func
    def tree_update(i):
        """Replay disk i's path to the root; stop where a node's winner no longer changes.  Each
        level reads the sibling and the old parent, neither of which the level below wrote."""
        k = P + i
        w = i
        tw = ev_time[i]
        tree_t[k] = tw
        while k > 1:
            k, nw, nt = step(k, w, tw)
            w0 = tree[k]
            if nw == w0 and nt == tree_t[k] and w0 != i:
                break
            tree[k] = nw
            tree_t[k] = nt
            w = nw
            tw = nt

    @ti.func
    def tree_update_winner(i):
        """Replay disk i's whole path, unrolled, with no test for an early stop (correct for any disk).
        For the disk whose event was just popped: it won at every node of its path, so
        tree_update could not stop early anyway."""
        k = P + i
        w = i
        tw = ev_time[i]
        tree_t[k] = tw
        for _ in ti.static(range(LEVELS)):
            k, w, tw = step(k, w, tw)
            tree[k] = w
            tree_t[k] = tw

    return SimpleNamespace(settle=settle, tree_update=tree_update, tree_update_winner=tree_update_winner)
