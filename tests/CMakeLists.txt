add_subdirectory(core)

# Plain-Python tests of the scripts' bpy-free modules.
add_test(NAME scripts.unittest
  COMMAND ${Python3_EXECUTABLE} -m unittest discover -s ${CMAKE_CURRENT_SOURCE_DIR}/scripts -p "test_*.py" -v)
set_tests_properties(scripts.unittest PROPERTIES
  ENVIRONMENT "PYTHONPATH=${CMAKE_SOURCE_DIR}/scripts")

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
    set_tests_properties(blender.${test_name} PROPERTIES TIMEOUT 900
      ENVIRONMENT "PTF_CLI=$<TARGET_FILE:ptf>")
  endforeach()

  # Files across Blenders (issue 14): a scene saved bound by another patched Blender
  # (-DPTF_BLENDER_WRITER=build/blender-3.4.1/bin/blender) opens in PTF_BLENDER bound and deforming
  # identically. Only when both are built.
  if(PTF_BLENDER_WRITER)
    set(PTF_CROSS_DIR ${CMAKE_CURRENT_BINARY_DIR}/cross_version)
    file(MAKE_DIRECTORY ${PTF_CROSS_DIR})
    add_test(NAME blender.cross_version_write
      COMMAND ${PTF_BLENDER_WRITER} -b --factory-startup --python-exit-code 1
              --python ${CMAKE_CURRENT_SOURCE_DIR}/blender/cross_version.py -- write ${PTF_CROSS_DIR})
    set_tests_properties(blender.cross_version_write PROPERTIES FIXTURES_SETUP cross_version)
    add_test(NAME blender.cross_version_check
      COMMAND ${PTF_BLENDER} -b --factory-startup --python-exit-code 1
              --python ${CMAKE_CURRENT_SOURCE_DIR}/blender/cross_version.py -- check ${PTF_CROSS_DIR})
    set_tests_properties(blender.cross_version_check PROPERTIES FIXTURES_REQUIRED cross_version)
  endif()

  # Once in a real window: Xvfb, Mesa's software OpenGL, a screenshot of the panels.
  find_program(PTF_XVFB_RUN xvfb-run REQUIRED)
  add_test(NAME blender_gui.panels_in_window
    COMMAND ${PTF_XVFB_RUN} -a -s "-screen 0 1600x900x24"
            ${PTF_BLENDER} --factory-startup --python ${CMAKE_CURRENT_SOURCE_DIR}/gui/test_panels_in_window.py
            -- ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(blender_gui.panels_in_window PROPERTIES TIMEOUT 300)

  # The farm (issue 15): rebind and regression array jobs on a real single-node Slurm cluster that
  # the test starts (scripts/slurm_local.sh: munged, slurmctld, slurmd in PTF_FARM_TEST_DIR) and
  # stops. It runs two Blender tasks at once and cancels one half-way: PROCESSORS 2 keeps ctest -j
  # from running other tests beside it on two cores; the lock keeps two farm tests off one cluster.
  find_program(PTF_SLURMCTLD slurmctld)
  find_program(PTF_MUNGED munged PATHS /usr/sbin /sbin)
  if(NOT PTF_SLURMCTLD OR NOT PTF_MUNGED)
    message(FATAL_ERROR "slurmctld / munged not found (the farm test runs a local Slurm cluster): "
                        "scripts/install_deps.sh --blender installs slurm-wlm and munge")
  endif()
  add_test(NAME farm.slurm_cluster
    COMMAND ${PTF_BLENDER} -b --factory-startup --python-exit-code 1
            --python ${CMAKE_CURRENT_SOURCE_DIR}/farm/test_farm.py)
  set_tests_properties(farm.slurm_cluster PROPERTIES TIMEOUT 600 PROCESSORS 2
    RESOURCE_LOCK slurm_local_cluster
    ENVIRONMENT "PTF_PYTHON=${Python3_EXECUTABLE};PTF_FARM_TEST_DIR=${CMAKE_CURRENT_BINARY_DIR}/farm")
endif()
