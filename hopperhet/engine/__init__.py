"""The event-driven engine: inelastic hard disks under gravity, in Taichi.

- :mod:`.roots`      cancellation-free first-contact roots of quadratics and quartics
- :mod:`.prediction` when each kind of event happens (pure ``ti.func``)
- :mod:`.collision`  what each collision does to velocities (pure ``ti.func``)
- :mod:`.events`     event kinds and status codes; one module per event family, each with its
                     ``predict`` and ``apply`` and the invariant it keeps: :mod:`.events.pair`,
                     :mod:`.events.wall`, :mod:`.events.corner`, :mod:`.events.cell` (cell
                     crossings), :mod:`.events.outlet` (with re-insertion)
- :mod:`.dynamics`   free flight on parabolas, advancing a disk to a time
- :mod:`.cells`      the cell grid and its lists
- :mod:`.calendar`   the tournament tree over the next event times
- :mod:`.ordering`   the order of the disks in memory (cell order along a Hilbert curve), the
                     re-sort at synchronisations of large scenes (NumPy, between batches)
- :mod:`.kernels`    the kernels (event loop, synchronisation, prediction), assembled from the
                     families the scene has
- :mod:`.engine`     the state (fields), runtime parameters and the Python driver
- :mod:`.pool`       compiled engines reused within a process (re-bound to a new spec)

The engine reads scene data only through its spec and its method arguments (the re-insertion
surface comes with each ``prepare``); it never calls back into the simulation layer.
"""
