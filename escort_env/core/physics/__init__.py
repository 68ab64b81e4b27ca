"""The plant: the vehicle model (eq. 3-10), its integrators, the state, obstacles, contacts and
the batched simulator ``Sim`` (docs/equations.md §1)."""
