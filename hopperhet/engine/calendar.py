"""The event calendar: a tournament tree over every disk's next event time.

tree[P + i] = i and tree_t[P + i] = ev_time[i] are the leaves (P: the disk capacity, a power of two >= N;
leaves past N hold -1 at +inf); node k holds the earlier of its children, ties going to the
lower disk index, so tree[1] is the disk whose event comes next.  Invariant: every node is
the winner of its two children (restored along one path by ``tree_update`` after a disk's
prediction changes; rebuilt bottom-up by ``settle`` at each synchronisation).
"""
from types import SimpleNamespace

import taichi as ti


def build(e) -> SimpleNamespace:
    """settle(k) and tree_update(i) over engine ``e``'s tree."""
    P = e.P
    tree, tree_t, ev_time = e.tree, e.tree_t, e.ev_time

    @ti.func
    def settle(k):
        """Node k takes the earlier of its children (ties to the lower disk index)."""
        a = tree[2 * k]
        b = tree[2 * k + 1]
        ta = tree_t[2 * k]
        tb = tree_t[2 * k + 1]
        # selects, not a branch: which child wins is a coin toss the branch predictor loses
        take_b = (b >= 0) & ((a < 0) | (tb < ta) | ((tb == ta) & (b < a)))
        tree[k] = ti.select(take_b, b, a)
        tree_t[k] = ti.select(take_b, tb, ta)

    @ti.func
    def tree_update(i):
        """Replay disk i's path to the root; stop where a node's winner no longer changes."""
        leaf = P + i
        tree_t[leaf] = ev_time[i]
        k = leaf >> 1
        while k >= 1:
            w0 = tree[k]
            t0 = tree_t[k]
            settle(k)
            if tree[k] == w0 and tree_t[k] == t0 and w0 != i:
                break
            k >>= 1

    return SimpleNamespace(settle=settle, tree_update=tree_update)
