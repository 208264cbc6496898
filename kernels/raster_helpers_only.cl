// Comes before kernels/raster.cl in the program of kernels/samples.cl: raster.cl then contributes its
// helper functions only, not its kernels (those belong to the raster program; render/cl/context.cpp
// kPrograms).
#define RASTER_HELPERS_ONLY 1
