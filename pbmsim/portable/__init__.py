"""Elementary functions with the same bits on every x86-64 CPU (see ``elementary``'s docstring):
``sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh exp log log2 log10 power hypot``,
each within 1 ulp of the correctly rounded value, broadcasting like numpy's ufuncs; and
``power_of``/``whole_power``, whole powers up to 4 as products."""

from pbmsim.portable.elementary import (
    __all__,
    arccos,
    arcsin,
    arctan,
    arctan2,
    cos,
    cosh,
    exp,
    hypot,
    log,
    log2,
    log10,
    power,
    sin,
    sinh,
    tan,
    tanh,
)
from pbmsim.portable.products import power_of, whole_power  # whole powers as products (within 3 ulp)
