#pragma once
// Surface extraction from images and masks: marching tetrahedra on the Kuhn (Freudenthal)
// triangulation of the voxel-centre lattice — six tetrahedra per cube around the (0,0,0)–
// (1,1,1) diagonal, split identically in every cube so neighbouring cubes share faces
// (Doi & Koide 1991; the case table is derived from the tetrahedron's orientation, so there
// are no ambiguous cases). Values exactly at the iso value count as outside (a symbolic
// perturbation), which makes the iso value regular: the output is a closed (the grid is
// padded by one layer of outside values), edge- and vertex-manifold triangle mesh with every
// face oriented outwards (counter-clockwise seen from outside), in world mm.
//
// Optional smoothing: Taubin's λ|μ umbrella filter (Taubin 1995), then a uniform scaling
// about the centroid that restores the enclosed volume of the unsmoothed surface.
#include <limits>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

struct IsosurfaceParams {
  double iso = 0.0;            // level (image units)
  bool inside_above = false;   // false: inside where value < iso (SDFs); true: value > iso
  int smoothing_iterations = 0;  // Taubin λ|μ pairs (0: none)
  double lambda = 0.5;         // Taubin shrink step, in (0, 1)
  double mu = -0.53;           // Taubin inflate step, < −lambda
  bool preserve_volume = true; // rescale about the centroid to the unsmoothed volume
  // Value assumed beyond the grid (it must count as outside); NaN: as far outside as the
  // most outside voxel (at least just outside the iso value).
  double border_value = std::numeric_limits<double>::quiet_NaN();
};

struct IsosurfaceResult {
  TriangleMesh mesh;   // world mm, outward oriented
  Report report;       // details: vertices, faces, volume_mm3, volume_before_smoothing_mm3, euler
};

// Throws reg::Error for an invalid grid, non-finite voxels or bad smoothing parameters.
// An image with nothing inside gives an empty mesh (report details say so).
IsosurfaceResult extract_isosurface(const ImageF& image, const IsosurfaceParams& params = {},
                                    Progress& progress = null_progress());

// Mask → surface: the 0.5 level of the mask (1 inside, 0 outside), so vertices lie halfway
// between inside and outside voxel centres (on the faces of the voxel-cell staircase).
IsosurfaceResult mask_surface(const Mask& mask, int smoothing_iterations = 0, bool preserve_volume = true,
                              Progress& progress = null_progress());

// Taubin λ|μ smoothing in place (uniform weights), `iterations` λ/μ pairs; returns the
// enclosed-volume ratio after/before (1 when rescaled).
double taubin_smooth(TriangleMesh& mesh, int iterations, double lambda = 0.5, double mu = -0.53,
                     bool preserve_volume = true);

}  // namespace reg
