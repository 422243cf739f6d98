"""occluscope core: the method and the simulation (numpy/shapely only)."""
