# Finds OpenSubdiv's CPU library (libosdCPU) and headers.
# Debian's libosd-dev ships an OpenSubdivConfig.cmake whose targets name static libraries that the
# package does not contain, so the config file cannot be used. Defines OpenSubdiv::osdCPU.
find_path(OpenSubdivCPU_INCLUDE_DIR opensubdiv/far/topologyRefiner.h)
find_library(OpenSubdivCPU_LIBRARY NAMES osdCPU)
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OpenSubdivCPU REQUIRED_VARS OpenSubdivCPU_LIBRARY OpenSubdivCPU_INCLUDE_DIR)
if(OpenSubdivCPU_FOUND AND NOT TARGET OpenSubdiv::osdCPU)
  add_library(OpenSubdiv::osdCPU UNKNOWN IMPORTED)
  set_target_properties(OpenSubdiv::osdCPU PROPERTIES
    IMPORTED_LOCATION "${OpenSubdivCPU_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${OpenSubdivCPU_INCLUDE_DIR}")
endif()
mark_as_advanced(OpenSubdivCPU_INCLUDE_DIR OpenSubdivCPU_LIBRARY)
