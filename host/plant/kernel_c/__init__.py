"""The plant's compiled kernel: one midpoint step of the GVS arm in one C call (cffi).

plant_kernel.c / .h: the C99 source; build.py: builds and loads it; binding.py: the
integrator that drives it with the interface of host/plant/integrator.py's MidpointIntegrator.
Selected with ``PlantConfig(kernel="c")`` (host/plant/kernels.py); see docs/plant.md.
"""
