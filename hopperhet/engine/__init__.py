"""The event-driven engine: inelastic hard disks under gravity, in Taichi.

- :mod:`.events`     event kinds and status codes
- :mod:`.roots`      cancellation-free first-contact roots of quadratics and quartics
- :mod:`.prediction` when each kind of event happens (pure ``ti.func``)
- :mod:`.collision`  what each collision does to velocities (pure ``ti.func``)
- :mod:`.engine`     the state (fields) and the kernels: the serialized event loop,
                     synchronisation and prediction of every disk
- :mod:`.pool`       compiled engines reused within a process (re-bound to a new spec)

The engine reads scene data only through its spec and its method arguments (the re-insertion
surface comes with each ``prepare``); it never calls back into the simulation layer.
"""
