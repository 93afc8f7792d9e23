"""Fast paths behind the force interface: the same forces, bit for bit, computed faster.

``offset_runs`` evaluates a generated mesh's springs on slices of the state (numpy), and
``compiled`` runs gravity, drag, springs and whole symplectic Euler steps as numba kernels. Both
add every force in the order of ``Springs.evaluation_order``, which is what keeps their bits
equal to the plain numpy path's.
"""
