"""Control algorithms of the i²Snake platform (pure core: numpy, pinocchio, numba)."""
