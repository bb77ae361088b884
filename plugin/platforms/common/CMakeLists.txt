# Common CUDA/OpenCL kernels of DEMContactForce and DEMAdamsIntegrator (docs/gpu.md, docs/native.md):
# one source each, written against OpenMM's common compute framework, compiled into the OpenCL and
# CUDA platform libraries (plugin/platforms/opencl, plugin/platforms/cuda). This directory embeds the
# kernel sources as C++ strings and exports the list of common sources and headers to them.

set(VIBRO_COMMON_KERNEL_CPP "${CMAKE_CURRENT_BINARY_DIR}/CommonDEMKernelSources.cpp")
set(VIBRO_KERNEL_DEFINITIONS "")
foreach(kernel demContact demAdams)
  set(kernel_file "${CMAKE_CURRENT_SOURCE_DIR}/src/kernels/${kernel}.cc")
  # Embedded at configure time; a change of a kernel file re-runs the configuration.
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${kernel_file}")
  file(READ "${kernel_file}" kernel_text)
  string(APPEND VIBRO_KERNEL_DEFINITIONS
         "const std::string VibroOpenMM::CommonDEMKernelSources::${kernel} = R\"VIBRO_KERNEL(\n${kernel_text})VIBRO_KERNEL\";\n")
endforeach()
# The contact laws, shared with the Reference kernels (compiled in front of demContact).
set(laws_file "${CMAKE_CURRENT_SOURCE_DIR}/../../openmmapi/include/internal/DEMContactLaws.h")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${laws_file}")
file(READ "${laws_file}" laws_text)
string(APPEND VIBRO_KERNEL_DEFINITIONS
       "const std::string VibroOpenMM::CommonDEMKernelSources::demContactLaws = R\"VIBRO_KERNEL(\n#define DEM_LAW_DEVICE\n#define dem_real mixed\n${laws_text})VIBRO_KERNEL\";\n")
file(CONFIGURE OUTPUT "${VIBRO_COMMON_KERNEL_CPP}" @ONLY CONTENT
"// Generated from src/kernels/*.cc by plugin/platforms/common/CMakeLists.txt; do not edit.
#include \"CommonDEMKernelSources.h\"
@VIBRO_KERNEL_DEFINITIONS@")

set(VIBRO_COMMON_SOURCES "${CMAKE_CURRENT_SOURCE_DIR}/src/CommonDEMKernels.cpp"
    "${CMAKE_CURRENT_SOURCE_DIR}/src/CommonDEMAdamsKernels.cpp" "${VIBRO_COMMON_KERNEL_CPP}"
    CACHE INTERNAL "Common CUDA/OpenCL sources of the DEM plugin")
set(VIBRO_COMMON_INCLUDE_DIR "${CMAKE_CURRENT_SOURCE_DIR}/include" CACHE INTERNAL
    "Headers of the common CUDA/OpenCL kernels")
