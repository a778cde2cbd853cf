#include "reg/io/nifti_io.hpp"

#include <nifti2_io.h>

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <vector>

#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"

namespace reg {
namespace {

struct NimDeleter {
  void operator()(nifti_image* p) const { nifti_image_free(p); }
};
using NimPtr = std::unique_ptr<nifti_image, NimDeleter>;

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

void quiet_niftiio() {
  // niftiio prints its own multi-line diagnostics at level >= 1; we report one line ourselves.
  static bool once = [] {
    nifti_set_debug_level(0);
    return true;
  }();
  (void)once;
}

struct RawHeader {
  int version = 1;
  double pixdim[8] = {0};
};

// The header as stored (before niftiio's repairs).
RawHeader read_raw_header(const std::string& path) {
  int nver = 0;
  // check = 0: niftiio 3.0.1 calls valid NIfTI-2 headers "bad" (nifti_image_read validated it).
  void* h = nifti_read_header(path.c_str(), &nver, 0);
  if (!h) fail_file(path, "not a readable NIfTI-1/2 header (corrupt or truncated file)");
  RawHeader r;
  r.version = nver;
  if (nver == 2) {
    const auto* h2 = static_cast<const nifti_2_header*>(h);
    for (int d = 0; d < 8; ++d) r.pixdim[d] = h2->pixdim[d];
  } else {
    const auto* h1 = static_cast<const nifti_1_header*>(h);
    for (int d = 0; d < 8; ++d) r.pixdim[d] = h1->pixdim[d];
  }
  free(h);
  return r;
}

// The voxel data of a single-file NIfTI, read from `path` itself. niftiio's own loader is not
// used because (niftiio 3.0.1) nifti_image_load looks the data file up again by basename —
// reading x.nii when asked for x.nii.gz if both exist — and silently replaces NaN/Inf
// floats by 0, which would hide bad voxels from the finiteness checks.
void load_voxels(nifti_image* nim, const std::string& path) {
  const std::size_t bytes = static_cast<std::size_t>(nim->nbyper) * static_cast<std::size_t>(nim->nvox);
  if (nim->nbyper <= 0 || nim->nvox <= 0) fail_file(path, "header describes no voxel data");
  znzFile fp = znzopen(path.c_str(), "rb", nifti_is_gzfile(path.c_str()));
  if (znz_isnull(fp)) fail_file(path, "cannot open the voxel data");
  if (znzseek(fp, static_cast<znz_off_t>(nim->iname_offset), SEEK_SET) < 0) {
    znzclose(fp);
    fail_file(path, "voxel data is truncated or unreadable");
  }
  nim->data = std::calloc(1, bytes);
  if (!nim->data) {
    znzclose(fp);
    fail_file(path, "out of memory for the voxel data");
  }
  const std::size_t got = znzread(nim->data, 1, bytes, fp);
  znzclose(fp);
  if (got != bytes) fail_file(path, "voxel data is truncated or unreadable");
  if (nim->swapsize > 1 && nim->byteorder != nifti_short_order())
    nifti_swap_Nbytes(static_cast<int64_t>(bytes / nim->swapsize), nim->swapsize, nim->data);
}

NimPtr open_nifti(const std::string& path, bool read_data) {
  quiet_niftiio();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) fail_file(path, "no such file");
  if (std::filesystem::is_directory(path, ec)) fail_file(path, "is a directory, not a file");
  if (!is_nifti_path(path)) fail_file(path, "not a NIfTI file name (expected .nii or .nii.gz)");
  NimPtr nim(nifti_image_read(path.c_str(), 0));
  if (!nim) fail_file(path, "not a readable NIfTI-1/2 header (corrupt or truncated file)");
  // niftiio silently replaces zero or non-finite pixdim by 1; the raw header tells the truth.
  // The spacing comes from pixdim unless an sform is present (then from its columns).
  if (nim->sform_code <= 0) {
    const RawHeader raw = read_raw_header(path);
    for (int d = 1; d <= 3; ++d)
      if (!std::isfinite(raw.pixdim[d]) || raw.pixdim[d] <= 0)
        fail_file(path, "voxel spacing must be positive (pixdim[" + std::to_string(d) + "] is " +
                            std::to_string(raw.pixdim[d]) + " mm)");
  }
  if (read_data) {
    load_voxels(nim.get(), path);
  }
  return nim;
}

Geometry geometry_from_nim(const nifti_image* nim, const std::string& path) {
  Geometry g;
  g.size = {static_cast<int>(nim->nx), static_cast<int>(std::max<int64_t>(nim->ny, 1)),
            static_cast<int>(std::max<int64_t>(nim->nz, 1))};
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  if (nim->sform_code > 0) {
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) m(r, c) = nim->sto_xyz.m[r][c];
  } else if (nim->qform_code > 0) {
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) m(r, c) = nim->qto_xyz.m[r][c];
  } else {
    // NIfTI method 1: spacing only, no orientation.
    m.topLeftCorner<3, 3>() = Eigen::Vector3d(nim->dx, nim->dy, nim->dz).asDiagonal();
  }
  const Eigen::Matrix3d A = m.topLeftCorner<3, 3>();
  for (int d = 0; d < 3; ++d) {
    g.spacing[d] = A.col(d).norm();
    if (!std::isfinite(g.spacing[d]) || g.spacing[d] <= 0)
      fail_file(path, "voxel spacing must be positive (axis " + std::to_string(d) + " is " +
                          std::to_string(g.spacing[d]) + " mm)");
  }
  Eigen::Matrix3d D = A * g.spacing.cwiseInverse().asDiagonal();
  // Snap a nearly orthonormal direction (rounding in the file) to the closest rotation.
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(D, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if ((R - D).norm() > 1e-2) fail_file(path, "the voxel-to-world matrix has shear, which regfem does not support");
  g.direction = R;
  g.origin = m.topRightCorner<3, 1>();
  g.validate(path);
  return g;
}

// Voxel q of volume `vol` (component) as double, honouring the datatype.
template <class T>
void copy_scaled(const void* data, std::size_t offset, std::size_t n, double slope, double inter, float* out) {
  const T* p = static_cast<const T*>(data) + offset;
  for (std::size_t q = 0; q < n; ++q) out[q] = static_cast<float>(static_cast<double>(p[q]) * slope + inter);
}

void read_scaled(const nifti_image* nim, std::size_t offset, std::size_t n, float* out, const std::string& path) {
  double slope = nim->scl_slope, inter = nim->scl_inter;
  if (slope == 0 || !std::isfinite(slope)) {  // NIfTI: slope 0 means "no scaling"
    slope = 1;
    inter = 0;
  }
  if (!std::isfinite(inter)) inter = 0;
  switch (nim->datatype) {
    case NIFTI_TYPE_UINT8: copy_scaled<uint8_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_INT8: copy_scaled<int8_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_INT16: copy_scaled<int16_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_UINT16: copy_scaled<uint16_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_INT32: copy_scaled<int32_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_UINT32: copy_scaled<uint32_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_INT64: copy_scaled<int64_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_UINT64: copy_scaled<uint64_t>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_FLOAT32: copy_scaled<float>(nim->data, offset, n, slope, inter, out); break;
    case NIFTI_TYPE_FLOAT64: copy_scaled<double>(nim->data, offset, n, slope, inter, out); break;
    default: fail_file(path, "unsupported voxel datatype " + std::to_string(nim->datatype));
  }
}

void check_finite(const float* v, std::size_t n, const std::string& path) {
  for (std::size_t q = 0; q < n; ++q)
    if (!std::isfinite(v[q])) fail_file(path, "voxel " + std::to_string(q) + " is NaN or infinite");
}

NimPtr make_nim(const Geometry& g, int ndim, int nu, int datatype) {
  quiet_niftiio();
  int64_t dims[8] = {ndim, g.size[0], g.size[1], g.size[2], 1, nu, 1, 1};
  NimPtr nim(nifti_make_new_nim(dims, datatype, 1));
  if (!nim) fail("cannot allocate a NIfTI image");
  const Eigen::Matrix4d m = g.index_to_world();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) nim->sto_xyz.m[r][c] = m(r, c);
  nim->sform_code = NIFTI_XFORM_SCANNER_ANAT;
  nim->qform_code = NIFTI_XFORM_SCANNER_ANAT;
  nifti_dmat44_to_quatern(nim->sto_xyz, &nim->quatern_b, &nim->quatern_c, &nim->quatern_d, &nim->qoffset_x,
                          &nim->qoffset_y, &nim->qoffset_z, nullptr, nullptr, nullptr, &nim->qfac);
  nim->qto_xyz = nifti_quatern_to_dmat44(nim->quatern_b, nim->quatern_c, nim->quatern_d, nim->qoffset_x,
                                         nim->qoffset_y, nim->qoffset_z, g.spacing[0], g.spacing[1], g.spacing[2],
                                         nim->qfac);
  nim->dx = nim->pixdim[1] = g.spacing[0];
  nim->dy = nim->pixdim[2] = g.spacing[1];
  nim->dz = nim->pixdim[3] = g.spacing[2];
  nim->xyz_units = NIFTI_UNITS_MM;
  nim->scl_slope = 1;
  nim->scl_inter = 0;
  std::strncpy(nim->descrip, "regfem " REGFEM_VERSION, sizeof(nim->descrip) - 1);
  return nim;
}

// niftiio 3.0.1's nifti_image_write drops the header of NIfTI-2 output, so niftiio builds
// the header and we write it: 540-byte header, 4-byte extension flag, voxels at 544.
void write_nifti2(nifti_image* nim, const std::string& temp, const std::string& path) {
  nim->nifti_type = NIFTI_FTYPE_NIFTI2_1;
  nifti_2_header h;
  if (nifti_convert_nim2n2hdr(nim, &h) != 0) fail_file(path, "cannot build a NIfTI-2 header");
  h.vox_offset = 544;
  znzFile fp = znzopen(temp.c_str(), "wb", nifti_is_gzfile(temp.c_str()));
  if (znz_isnull(fp)) fail_file(path, "cannot open for writing");
  const char ext[4] = {0, 0, 0, 0};
  const std::size_t bytes = static_cast<std::size_t>(nim->nvox) * static_cast<std::size_t>(nim->nbyper);
  const bool ok = znzwrite(&h, 1, sizeof(h), fp) == sizeof(h) && znzwrite(ext, 1, 4, fp) == 4 &&
                  znzwrite(nim->data, 1, bytes, fp) == bytes;
  const bool closed = znzclose(fp) == 0;
  if (!ok || !closed) fail_file(path, "writing failed (disk full?)");
}

// gzip_mode: the zlib mode of a .nii.gz (nullptr: niftiio's default, "wb").
void write_nim(nifti_image* nim, const std::string& path, int version = 1, const char* gzip_mode = nullptr) {
  if (!is_nifti_path(path)) fail_file(path, "output must end in .nii or .nii.gz");
  AtomicFile out(path);
  if (nifti_set_filenames(nim, out.temp_path().c_str(), 0, 1) != 0) fail_file(path, "cannot set output name");
  if (!ends_with(path, ".gz")) gzip_mode = nullptr;
  if (version == 2) {
    write_nifti2(nim, out.temp_path(), path);
  } else if (gzip_mode) {
    nim->nifti_type = NIFTI_FTYPE_NIFTI1_1;
    znzFile fp = nifti_image_write_hdr_img(nim, 1, gzip_mode);  // as nifti_image_write, with the mode
    if (fp) free(fp);
  } else {
    nim->nifti_type = NIFTI_FTYPE_NIFTI1_1;
    nifti_image_write(nim);
  }
  // nifti_image_write returns nothing: read the header back (a .nii.gz may be < 348 bytes).
  std::error_code ec;
  // An uncompressed file holds at least the 348-byte header; a .nii.gz of a constant image
  // may compress to less than that, so only ask for a gzip header there.
  const std::uintmax_t min_size = ends_with(path, ".gz") ? 18 : 348;
  if (!std::filesystem::exists(out.temp_path(), ec) || std::filesystem::file_size(out.temp_path(), ec) < min_size)
    fail_file(path, "writing failed");
  out.commit();
}

}  // namespace

bool is_nifti_path(const std::string& path) { return ends_with(path, ".nii") || ends_with(path, ".nii.gz"); }

NiftiHeaderInfo read_nifti_header(const std::string& path) {
  NimPtr nim = open_nifti(path, false);
  NiftiHeaderInfo h;
  h.datatype = nim->datatype;
  h.intent_code = nim->intent_code;
  for (int d = 0; d < 8; ++d) h.dims[d] = static_cast<int>(nim->dim[d]);
  // nim->nifti_type says 1 for NIfTI-2 files in niftiio 3.0.1; ask the header reader.
  h.nifti_version = read_raw_header(path).version == 2 ? 2 : 1;
  return h;
}

ImageF read_image(const std::string& path, bool allow_nonfinite) {
  NimPtr nim = open_nifti(path, true);
  ImageF image;
  image.geometry = geometry_from_nim(nim.get(), path);
  const std::size_t n = image.geometry.voxel_count();
  if (static_cast<std::size_t>(nim->nvox) != n)
    fail_file(path, "has " + std::to_string(nim->nvox / static_cast<int64_t>(std::max<std::size_t>(n, 1))) +
                        " volumes; a scalar 3-D image is expected");
  image.voxels.resize(n);
  read_scaled(nim.get(), 0, n, image.voxels.data(), path);
  if (!allow_nonfinite) check_finite(image.voxels.data(), n, path);
  return image;
}

Image<short> read_labels(const std::string& path) {
  const ImageF f = read_image(path);
  Image<short> labels(f.geometry);
  for (std::size_t q = 0; q < f.voxels.size(); ++q) labels.voxels[q] = static_cast<short>(std::lround(f.voxels[q]));
  return labels;
}

Mask read_mask(const std::string& path) {
  const ImageF f = read_image(path);
  Mask m(f.geometry);
  for (std::size_t q = 0; q < f.voxels.size(); ++q) m.voxels[q] = f.voxels[q] != 0;
  return m;
}

static void write_image_version(const std::string& path, const ImageF& image, VoxelType type, int version) {
  image.geometry.validate(path);
  const int dt = type == VoxelType::UInt8 ? NIFTI_TYPE_UINT8 : type == VoxelType::Int16 ? NIFTI_TYPE_INT16 : NIFTI_TYPE_FLOAT32;
  NimPtr nim = make_nim(image.geometry, 3, 1, dt);
  const std::size_t n = image.voxels.size();
  if (type == VoxelType::Float32) {
    std::memcpy(nim->data, image.voxels.data(), n * sizeof(float));
  } else if (type == VoxelType::UInt8) {
    auto* p = static_cast<uint8_t*>(nim->data);
    for (std::size_t q = 0; q < n; ++q) p[q] = static_cast<uint8_t>(std::clamp(std::lround(image.voxels[q]), 0L, 255L));
  } else {
    auto* p = static_cast<int16_t*>(nim->data);
    for (std::size_t q = 0; q < n; ++q)
      p[q] = static_cast<int16_t>(std::clamp(std::lround(image.voxels[q]), -32768L, 32767L));
  }
  write_nim(nim.get(), path, version);
}

void write_image(const std::string& path, const ImageF& image, VoxelType type) { write_image_version(path, image, type, 1); }
void write_image_nifti2(const std::string& path, const ImageF& image, VoxelType type) {
  write_image_version(path, image, type, 2);
}

void write_labels(const std::string& path, const Image<short>& labels) {
  labels.geometry.validate(path);
  NimPtr nim = make_nim(labels.geometry, 3, 1, NIFTI_TYPE_INT16);
  std::memcpy(nim->data, labels.voxels.data(), labels.voxels.size() * sizeof(short));
  nim->intent_code = NIFTI_INTENT_LABEL;
  write_nim(nim.get(), path);
}

void write_mask(const std::string& path, const Mask& mask) {
  mask.geometry.validate(path);
  NimPtr nim = make_nim(mask.geometry, 3, 1, NIFTI_TYPE_UINT8);
  std::memcpy(nim->data, mask.voxels.data(), mask.voxels.size());
  write_nim(nim.get(), path);
}

DisplacementField read_field(const std::string& path) {
  NimPtr nim = open_nifti(path, true);
  DisplacementField u;
  u.geometry = geometry_from_nim(nim.get(), path);
  const std::size_t n = u.geometry.voxel_count();
  // Accept (X,Y,Z,1,3) as written by ITK/ANTs/NiftyReg and (X,Y,Z,3) as some tools write it.
  const bool five_d = nim->ndim == 5 && nim->dim[4] == 1 && nim->dim[5] == 3;
  const bool four_d = nim->ndim == 4 && nim->dim[4] == 3;
  if ((!five_d && !four_d) || static_cast<std::size_t>(nim->nvox) != 3 * n)
    fail_file(path, "not a displacement field: expected dimensions (X,Y,Z,1,3)");
  std::vector<float> comp(3 * n);
  read_scaled(nim.get(), 0, 3 * n, comp.data(), path);
  check_finite(comp.data(), comp.size(), path);
  u.voxels.resize(n);
  for (std::size_t q = 0; q < n; ++q) u.voxels[q] = Eigen::Vector3f(comp[q], comp[q + n], comp[q + 2 * n]);
  return u;
}

void write_field(const std::string& path, const DisplacementField& u) {
  u.geometry.validate(path);
  NimPtr nim = make_nim(u.geometry, 5, 3, NIFTI_TYPE_FLOAT32);
  nim->intent_code = NIFTI_INTENT_DISPVECT;
  std::strncpy(nim->intent_name, "u mm F=M(x+u)", sizeof(nim->intent_name) - 1);
  const std::size_t n = u.voxels.size();
  auto* p = static_cast<float*>(nim->data);
  for (std::size_t q = 0; q < n; ++q)
    for (int c = 0; c < 3; ++c) {
      if (!std::isfinite(u.voxels[q][c])) fail_file(path, "refusing to write a field with NaN or infinite vectors");
      p[q + c * n] = u.voxels[q][c];
    }
  // Run-length deflate: float vectors hardly match as strings (level 6 took 0.45 s for a 12 MB field
  // and saved 8 %); RLE is ~3.5x faster at the same size and still packs the zero runs.
  write_nim(nim.get(), path, 1, "wb6R");
}

}  // namespace reg
