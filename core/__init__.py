"""Pure-numpy core of Participating Media.

Nothing under ``core/`` imports bpy, gpu or openvdb: the scene model, the methods' numpy
implementations, the references and the metrics run in any Python with numpy.

Units everywhere: metres, 1/m for coefficients, W for power, W/sr for intensity,
W/m^2 for irradiance, radians for angles.
"""
