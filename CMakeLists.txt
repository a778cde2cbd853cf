cmake_minimum_required(VERSION 3.22)
project(regfem VERSION 0.1.0 LANGUAGES C CXX)

# Release by default: users run this on large volumes.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(REGFEM_WERROR "Treat warnings as errors" OFF)
option(REGFEM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(REGFEM_TESTS "Build the tests" ON)
option(REGFEM_BENCH "Build the benchmarks under tests/bench" ON)
option(REGFEM_TOOLS "Build the command-line tools" ON)

set(REGFEM_WARNINGS -Wall -Wextra -Wpedantic)
if(REGFEM_WERROR)
  list(APPEND REGFEM_WARNINGS -Werror)
endif()
if(REGFEM_SANITIZE)
  # -O1 -g1 after the build type's flags: the level ASan recommends, with line tables for the
  # reports' stack traces. A cold sanitizer build of the unit tests took 18 min at -O2 -g on 2
  # cores; the slowest unit compiles 2.2x faster (58 -> 26 s).
  add_compile_options(-O1 -g1)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(CLI11 CONFIG REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3 fftw3f)
pkg_check_modules(NLOPT REQUIRED IMPORTED_TARGET nlopt)
# niftiio (nifti2_io reads/writes NIfTI-1 and -2). Debian 12's NIFTIConfig.cmake points at
# /usr/lib paths that do not exist, so find the library directly.
find_path(NIFTI_INCLUDE_DIR nifti2_io.h PATH_SUFFIXES nifti REQUIRED)
find_library(NIFTI2_LIBRARY nifti2 REQUIRED)
find_library(ZNZ_LIBRARY znz REQUIRED)
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
find_path(NANOFLANN_INCLUDE_DIR nanoflann.hpp REQUIRED)

# Every source file under a library's src/ belongs to it: adding a file needs no CMake edit.
file(GLOB_RECURSE REG_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/libreg/src/*.cpp)
add_library(reg ${REG_SOURCES})
target_include_directories(reg PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/libreg/include)
target_include_directories(reg SYSTEM PRIVATE ${NIFTI_INCLUDE_DIR} ${HDF5_INCLUDE_DIRS})
target_include_directories(reg SYSTEM PUBLIC ${NANOFLANN_INCLUDE_DIR})
target_compile_options(reg PRIVATE ${REGFEM_WARNINGS})
target_link_libraries(reg PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json
  PkgConfig::FFTW3 PkgConfig::NLOPT ${OpenCV_LIBS}
  PRIVATE ${NIFTI2_LIBRARY} ${ZNZ_LIBRARY} ZLIB::ZLIB ${HDF5_C_LIBRARIES} m)
target_compile_definitions(reg PUBLIC REGFEM_VERSION="${PROJECT_VERSION}")
# CHOLMOD (supernodal Cholesky) for libreg's large sparse solves (surface NICP, Laplacian).
target_include_directories(reg SYSTEM PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(reg PRIVATE ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})

file(GLOB_RECURSE FEM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/libfem/src/*.cpp)
add_library(fem ${FEM_SOURCES})
target_include_directories(fem PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/libfem/include)
target_include_directories(fem SYSTEM PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_compile_options(fem PRIVATE ${REGFEM_WARNINGS})
target_link_libraries(fem PUBLIC reg PRIVATE ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})
# CGAL is header-only on Debian 12; libfem's mesher uses it with GMP/MPFR.
find_package(CGAL QUIET)
if(CGAL_FOUND)
  target_link_libraries(fem PRIVATE CGAL::CGAL)
  # GCC 12 reports maybe-uninitialized false positives inside CGAL's boost::optional
  # (Labeled_mesh_domain_3) at -O2 with sanitizers; our own code keeps the warning.
  file(GLOB CGAL_USING_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/libfem/src/mesh/tet_mesher_*.cpp)
  set_source_files_properties(${CGAL_USING_SOURCES} PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
  target_compile_definitions(fem PRIVATE REGFEM_HAVE_CGAL=1)
endif()

if(REGFEM_TOOLS)
  add_subdirectory(tools)
endif()
if(REGFEM_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
