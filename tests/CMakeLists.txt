add_subdirectory(core)

# Tests in the patched Blender (background mode, factory settings, scenes built by the scripts).
if(PTF_BLENDER)
  if(NOT EXISTS "${PTF_BLENDER}")
    message(FATAL_ERROR "PTF_BLENDER=${PTF_BLENDER} does not exist: run scripts/build_blender.sh")
  endif()
  file(GLOB PTF_BLENDER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/blender/test_*.py)
  foreach(test_file ${PTF_BLENDER_TESTS})
    get_filename_component(test_name ${test_file} NAME_WE)
    add_test(NAME blender.${test_name}
      COMMAND ${PTF_BLENDER} -b --factory-startup --python-exit-code 1 --python ${test_file})
    set_tests_properties(blender.${test_name} PROPERTIES TIMEOUT 900)
  endforeach()
endif()
