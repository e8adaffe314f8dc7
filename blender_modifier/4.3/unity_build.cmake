# Unity builds for Blender 4.3.2's heaviest libraries, to keep a cold build of the patched Blender
# inside CI's time (scripts/build_blender.sh passes this file as CMAKE_PROJECT_Blender_INCLUDE).
#
# Why: on two cores a cold build is dominated by the C++ front end re-parsing the same headers for
# every file (compiling editors/, blenkernel/ and the RNA at -O1 instead of -O2 saved nothing).
# Compiling ten files as one translation unit parses those headers once: seven files of
# editors/object took 2.3 s together against 7.3 s apart. Blender itself unity-builds only nodes/
# and the compositor (blender_set_target_unity_build); this extends the same CMake mechanism to the
# libraries below without touching Blender's CMake files.
#
# A file that cannot share a translation unit (two files define the same file-local name, a macro
# of one leaks into the next) is listed in ptf_unity_skip and compiled alone.

set(ptf_unity_batch_size 10)  # as Blender's own unity targets

# Targets by name (regular expressions, whole name). Not modifiers/ and shader_fx/: every file there
# defines the same file-local callbacks (init_data, panel_draw, ...), so none can share a unit.
set(ptf_unity_targets
  "bf_editor_.*" bf_blenkernel bf_rna bf_draw bf_blenlib bf_gpu "bf_python.*"
  bf_bmesh bf_depsgraph bf_windowmanager bf_geometry "bf_io_.*" bf_imbuf bf_animrig bf_sequencer
  bf_blenloader bf_render bf_asset_system bf_functions bf_blenfont
)

# Files compiled on their own (paths relative to Blender's source root).
set(ptf_unity_skip
  source/blender/blenlib/intern/rand.cc  # #define hash
  source/blender/blenlib/intern/rct.c
  source/blender/blenlib/intern/scanfill.c
  source/blender/blenlib/intern/kdtree_1d.c
  source/blender/blenlib/intern/kdtree_2d.c
  source/blender/blenlib/intern/kdtree_3d.c
  source/blender/blenlib/intern/DLRB_tree.c
  source/blender/blenlib/intern/array_utils.c
  source/blender/blenlib/intern/boxpack_2d.c
  source/blender/gpu/intern/gpu_codegen.cc
  source/blender/gpu/intern/gpu_compute.cc
  source/blender/makesrna/intern/rna_access_compare_override.cc
  source/blender/blenlib/intern/BLI_timer.c
  source/blender/blenlib/intern/astar.c
  source/blender/gpu/intern/gpu_batch_utils.cc
  source/blender/gpu/intern/gpu_capabilities.cc
  source/blender/editors/animation/keyframing.cc
  source/blender/editors/animation/keyingsets.cc
  source/blender/editors/armature/pose_lib_2.cc
  source/blender/editors/armature/pose_select.cc
  source/blender/editors/armature/pose_slide.cc
  source/blender/editors/armature/pose_transform.cc
  source/blender/editors/armature/pose_utils.cc
  source/blender/editors/curve/editcurve_select.cc
  source/blender/editors/curve/editfont_undo.cc
  source/blender/editors/curves/intern/curves_ops.cc
  source/blender/editors/gizmo_library/geometry/geom_cube_gizmo.cc
  source/blender/editors/gizmo_library/geometry/geom_dial_gizmo.cc
  source/blender/editors/interface/interface_button_sections.cc
  source/blender/editors/interface/interface_context_menu.cc
  source/blender/editors/interface/interface_handlers.cc
  source/blender/editors/io/io_grease_pencil.cc
  source/blender/editors/io/io_obj.cc
  source/blender/editors/mask/mask_ops.cc
  source/blender/editors/sculpt_paint/brushes/smooth_mask.cc
  source/blender/editors/sculpt_paint/brushes/snake_hook.cc
  source/blender/editors/sculpt_paint/brushes/thumb.cc
  source/blender/editors/sculpt_paint/brushes/layer.cc
  source/blender/editors/sculpt_paint/brushes/mask.cc
  source/blender/editors/sculpt_paint/brushes/multiplane_scrape.cc
  source/blender/editors/sculpt_paint/brushes/clay_thumb.cc
  source/blender/editors/sculpt_paint/brushes/draw.cc
  source/blender/editors/sculpt_paint/brushes/draw_sharp.cc
  source/blender/editors/sculpt_paint/brushes/clay.cc
  source/blender/editors/space_clip/tracking_select.cc
  source/blender/editors/space_clip/clip_ops.cc
  source/blender/editors/space_outliner/tree/tree_display_orphaned.cc
  source/blender/editors/space_outliner/tree/tree_display_override_library_hierarchies.cc
  source/blender/editors/space_sequencer/sequencer_timeline_draw.cc
  source/blender/editors/space_sequencer/sequencer_edit.cc
  source/blender/editors/space_view3d/view3d_context.cc
  source/blender/editors/space_view3d/view3d_cursor_snap.cc
  source/blender/editors/transform/transform_convert_sequencer_image.cc
  source/blender/editors/transform/transform_convert_sequencer_retiming.cc
  source/blender/editors/uvedit/uvedit_rip.cc
  source/blender/editors/uvedit/uvedit_select.cc
  source/blender/windowmanager/intern/wm_files_link.cc
  source/blender/blenkernel/intern/volume_to_mesh.cc
  source/blender/blenkernel/intern/wm_runtime.cc
  source/blender/blenkernel/intern/tracking.cc
  source/blender/blenkernel/intern/tracking_auto.cc
  source/blender/blenkernel/intern/subdiv_mesh.cc
  source/blender/blenkernel/intern/report.cc
  source/blender/blenkernel/intern/rigidbody.cc
  source/blender/blenkernel/intern/scene.cc
  source/blender/blenkernel/intern/screen.cc
  source/blender/blenkernel/intern/particle.cc
  source/blender/blenkernel/intern/pbvh_bmesh.cc
  source/blender/blenkernel/intern/object.cc
  source/blender/blenkernel/intern/packedFile.cc
  source/blender/blenkernel/intern/node.cc
  source/blender/blenkernel/intern/node_enum_definition.cc
  source/blender/blenkernel/intern/mesh_legacy_convert.cc
  source/blender/blenkernel/intern/modifier.cc
  source/blender/blenkernel/intern/mball_tessellate.cc
  source/blender/blenkernel/intern/mesh.cc
  source/blender/blenkernel/intern/main_namemap.cc
  source/blender/blenkernel/intern/mask.cc
  source/blender/blenkernel/intern/mask_rasterize.cc
  source/blender/blenkernel/intern/lib_override.cc
  source/blender/blenkernel/intern/lib_override_proxy_conversion.cc
  source/blender/blenkernel/intern/lib_remap.cc
  source/blender/blenkernel/intern/layer.cc
  source/blender/blenkernel/intern/image.cc
  source/blender/blenkernel/intern/icons.cc
  source/blender/blenkernel/intern/geometry_component_grease_pencil.cc
  source/blender/blenkernel/intern/geometry_component_instances.cc
  source/blender/blenkernel/intern/fcurve_driver.cc
  source/blender/blenkernel/intern/fmodifier.cc
  source/blender/blenkernel/intern/customdata.cc
  source/blender/blenkernel/intern/dynamicpaint.cc
  source/blender/blenkernel/intern/cachefile.cc
  source/blender/blenkernel/intern/callbacks.cc
  source/blender/blenkernel/intern/bpath.cc
  source/blender/blenkernel/intern/armature_deform.cc
  source/blender/blenkernel/intern/armature_update.cc
  source/blender/blenkernel/intern/asset.cc
  source/blender/blenkernel/intern/asset_edit.cc
  source/blender/blenkernel/intern/CCGSubSurf_legacy.cc
  source/blender/blenkernel/intern/addon.cc
  source/blender/blenkernel/intern/anim_data.cc
  source/blender/blenkernel/intern/anim_path.cc
  source/blender/blenkernel/intern/anim_sys.cc
  source/blender/bmesh/intern/bmesh_mesh_normals.cc
  source/blender/bmesh/intern/bmesh_mesh_tessellate.cc
  source/blender/bmesh/operators/bmo_fill_grid.cc
  source/blender/bmesh/operators/bmo_fill_holes.cc
  source/blender/draw/engines/overlay/overlay_image.cc
  source/blender/draw/engines/overlay/overlay_extra.cc
  source/blender/draw/engines/workbench/workbench_effect_outline.cc
  source/blender/draw/engines/workbench/workbench_engine.cc
  source/blender/draw/engines/workbench/workbench_effect_antialiasing.cc
  source/blender/draw/engines/workbench/workbench_effect_cavity.cc
  source/blender/draw/engines/basic/basic_shader.cc
  source/blender/draw/engines/compositor/compositor_engine.cc
  source/blender/draw/engines/image/image_engine.cc
  source/blender/blenloader/intern/versioning_legacy.cc
  source/blender/blenloader/intern/versioning_userdef.cc
  source/blender/blenloader/intern/readfile.cc
  source/blender/blenloader/intern/undofile.cc
  source/blender/blenloader/intern/versioning_250.cc
  source/blender/depsgraph/intern/eval/deg_eval_copy_on_write.cc
  source/blender/geometry/intern/reorder.cc
  source/blender/geometry/intern/mesh_split_edges.cc
  source/blender/geometry/intern/add_curves_on_mesh.cc
  source/blender/imbuf/intern/filter.cc
  source/blender/imbuf/intern/format_bmp.cc
  source/blender/sequencer/intern/proxy.cc
  source/blender/sequencer/intern/proxy_job.cc
  source/blender/sequencer/intern/render.cc
  source/blender/sequencer/intern/sequencer.cc
  source/blender/sequencer/intern/sound.cc
  source/blender/sequencer/intern/strip_add.cc
  source/blender/sequencer/intern/strip_connect.cc
  source/blender/sequencer/intern/image_cache.cc
  source/blender/python/bmesh/bmesh_py_types_customdata.cc
  source/blender/python/bmesh/bmesh_py_utils.cc
  source/blender/editors/gizmo_library/gizmo_types/cage3d_gizmo.cc
  source/blender/editors/sculpt_paint/brushes/rotate.cc
  source/blender/editors/sculpt_paint/brushes/smooth.cc
  source/blender/editors/sculpt_paint/brushes/topology_slide.cc
  source/blender/editors/sculpt_paint/brushes/draw_vector_displacement.cc
  source/blender/editors/sculpt_paint/brushes/elastic_deform.cc
  source/blender/editors/sculpt_paint/brushes/enhance_details.cc
  source/blender/editors/sculpt_paint/brushes/clay_strips.cc
  source/blender/editors/space_outliner/tree/tree_display_override_library_properties.cc
  source/blender/editors/space_outliner/tree/tree_display_scenes.cc
  source/blender/editors/space_view3d/view3d_buttons.cc
  source/blender/editors/space_view3d/view3d_camera_control.cc
  source/blender/editors/uvedit/uvedit_path.cc
  source/blender/editors/uvedit/uvedit_smart_stitch.cc
  source/blender/blenkernel/intern/vfontdata_freetype.cc
  source/blender/blenkernel/intern/viewer_path.cc
  source/blender/blenkernel/intern/volume_grid_file_cache.cc
  source/blender/blenkernel/intern/volume_render.cc
  source/blender/blenkernel/intern/shader_fx.cc
  source/blender/blenkernel/intern/shrinkwrap.cc
  source/blender/blenkernel/intern/undo_system.cc
  source/blender/blenkernel/intern/unit.cc
  source/blender/blenkernel/intern/instances.cc
  source/blender/blenkernel/intern/ipo.cc
  source/blender/blenkernel/intern/keyconfig.cc
  source/blender/blenkernel/intern/lattice.cc
  source/blender/blenkernel/intern/gpencil_modifier_legacy.cc
  source/blender/blenkernel/intern/gpencil_update_cache_legacy.cc
  source/blender/blenkernel/intern/grease_pencil.cc
  source/blender/blenkernel/intern/brush.cc
  source/blender/blenkernel/intern/bvhutils.cc
  source/blender/blenkernel/intern/appdir.cc
  source/blender/blenlib/intern/buffer.c
  source/blender/blenlib/intern/easing.c
  source/blender/bmesh/operators/bmo_fill_attribute.cc
  source/blender/bmesh/operators/bmo_fill_edgeloop.cc
  source/blender/draw/engines/workbench/workbench_state.cc
  source/blender/draw/engines/workbench/workbench_volume.cc
  source/blender/draw/engines/overlay/overlay_edit_curves.cc
  source/blender/draw/engines/workbench/workbench_effect_dof.cc
  source/blender/draw/engines/workbench/workbench_materials.cc
  source/blender/draw/engines/eevee_next/eevee_lightprobe_volume.cc
  source/blender/draw/engines/eevee_next/eevee_lookdev.cc
  source/blender/draw/engines/basic/basic_engine.cc
  source/blender/draw/engines/image/image_shader.cc
  source/blender/blenloader/intern/versioning_260.cc
  source/blender/blenloader/intern/versioning_270.cc
  source/blender/depsgraph/intern/eval/deg_eval_flush.cc
  source/blender/gpu/intern/gpu_matrix.cc
  source/blender/imbuf/intern/filetype.cc
  source/blender/imbuf/intern/format_dds.cc
  source/blender/modifiers/intern/MOD_uvproject.cc
  source/blender/modifiers/intern/MOD_volume_displace.cc
  source/blender/modifiers/intern/MOD_weighted_normal.cc
  source/blender/modifiers/intern/MOD_weightvgedit.cc
  source/blender/modifiers/intern/MOD_remesh.cc
  source/blender/modifiers/intern/MOD_screw.cc
  source/blender/modifiers/intern/MOD_shrinkwrap.cc
  source/blender/modifiers/intern/MOD_laplaciansmooth.cc
  source/blender/modifiers/intern/MOD_lattice.cc
  source/blender/modifiers/intern/MOD_grease_pencil_offset.cc
  source/blender/modifiers/intern/MOD_grease_pencil_weight_angle.cc
  source/blender/modifiers/intern/MOD_edgesplit.cc
  source/blender/modifiers/intern/MOD_fluid.cc
  source/blender/modifiers/intern/MOD_grease_pencil_array.cc
  source/blender/modifiers/intern/MOD_array.cc
  source/blender/modifiers/intern/MOD_bevel.cc
  source/blender/modifiers/intern/MOD_cast.cc
  source/blender/modifiers/intern/MOD_cloth.cc
  source/blender/modifiers/intern/MOD_collision.cc
  source/blender/shader_fx/intern/FX_shader_flip.cc
  source/blender/editors/sculpt_paint/brushes/inflate.cc
  source/blender/editors/sculpt_paint/brushes/multires_displacement_eraser.cc
  source/blender/editors/sculpt_paint/brushes/multires_displacement_smear.cc
  source/blender/editors/sculpt_paint/brushes/pinch.cc
  source/blender/editors/space_view3d/view3d_gizmo_forcefield.cc
  source/blender/editors/space_view3d/view3d_gizmo_geometry_nodes.cc
  source/blender/editors/uvedit/uvedit_ops.cc
  source/blender/editors/uvedit/uvedit_unwrap_ops.cc
  source/blender/blenkernel/intern/subdiv_foreach.cc
  source/blender/blenkernel/intern/subdiv_modifier.cc
  source/blender/blenkernel/intern/subsurf_ccg.cc
  source/blender/blenkernel/intern/text.cc
  source/blender/blenkernel/intern/subdiv_displacement_multires.cc
  source/blender/blenkernel/intern/softbody.cc
  source/blender/blenkernel/intern/pbvh.cc
  source/blender/blenkernel/intern/image_gen.cc
  source/blender/blenkernel/intern/image_gpu.cc
  source/blender/blenkernel/intern/kelvinlet.cc
  source/blender/blenkernel/intern/key.cc
  source/blender/blenkernel/intern/idprop.cc
  source/blender/blenkernel/intern/curve_bevel.cc
  source/blender/blenkernel/intern/curve_bezier.cc
  source/blender/blenkernel/intern/curve_catmull_rom.cc
  source/blender/blenkernel/intern/anonymous_attribute_id.cc
  source/blender/blenkernel/intern/armature.cc
  source/blender/blenkernel/intern/armature_selection.cc
  source/blender/blenlib/intern/endian_switch.c
  source/blender/blenlib/intern/expr_pylike_eval.c
  source/blender/bmesh/operators/bmo_edgenet.cc
  source/blender/bmesh/operators/bmo_extrude.cc
  source/blender/draw/engines/workbench/workbench_mesh_passes.cc
  source/blender/draw/engines/workbench/workbench_resources.cc
  source/blender/draw/engines/eevee_next/eevee_lut.cc
  source/blender/draw/engines/eevee_next/eevee_material.cc
  source/blender/draw/engines/eevee_next/eevee_ambient_occlusion.cc
  source/blender/draw/engines/eevee_next/eevee_camera.cc
  source/blender/draw/engines/eevee_next/eevee_depth_of_field.cc
  source/blender/draw/engines/eevee_next/eevee_engine.cc
  source/blender/blenloader/intern/versioning_280.cc
  source/blender/depsgraph/intern/eval/deg_eval_runtime_backup.cc
  source/blender/imbuf/intern/divers.cc
  source/blender/imbuf/intern/format_hdr.cc
  source/blender/editors/space_file/filesel.cc
  source/blender/editors/space_view3d/view3d_gizmo_navigate.cc
  source/blender/editors/space_view3d/view3d_gizmo_navigate_type.cc
  source/blender/blenkernel/intern/workspace.cc
  source/blender/blenkernel/intern/world.cc
  source/blender/blenkernel/intern/studiolight.cc
  source/blender/blenkernel/intern/light.cc
  source/blender/blenkernel/intern/light_linking.cc
  source/blender/blenkernel/intern/grease_pencil_convert_legacy.cc
  source/blender/blenkernel/intern/grease_pencil_vertex_groups.cc
  source/blender/blenkernel/intern/icons_rasterize.cc
  source/blender/blenkernel/intern/context.cc
  source/blender/blenkernel/intern/attribute.cc
  source/blender/blenkernel/intern/attribute_access.cc
  source/blender/bmesh/operators/bmo_offset_edgeloops.cc
  source/blender/bmesh/operators/bmo_planar_faces.cc
  source/blender/draw/engines/workbench/workbench_shader_cache.cc
  source/blender/draw/engines/workbench/workbench_shadow.cc
  source/blender/blenloader/intern/versioning_290.cc
  source/blender/depsgraph/intern/eval/deg_eval_runtime_backup_animation.cc
  source/blender/imbuf/intern/colormanagement.cc
  source/blender/imbuf/intern/format_png.cc
  source/blender/editors/space_view3d/view3d_gizmo_empty.cc
  source/blender/editors/space_view3d/view3d_gizmo_light.cc
  source/blender/asset_system/intern/asset_catalog_definition_file.cc
  source/blender/asset_system/intern/asset_library_all.cc
  source/blender/blenkernel/intern/mesh_validate.cc
  source/blender/blenkernel/intern/material.cc
  source/blender/blenkernel/intern/mesh_convert.cc
  source/blender/blenkernel/intern/crazyspace.cc
  source/blender/blenkernel/intern/cryptomatte.cc
  source/blender/blenkernel/intern/curve.cc
  source/blender/blenkernel/intern/anim_visualization.cc
  source/blender/blenkernel/intern/asset_weak_reference.cc
  source/blender/blenlib/intern/filereader_memory.c
  source/blender/blenlib/intern/filereader_zstd.c
  source/blender/bmesh/operators/bmo_poke.cc
  source/blender/bmesh/operators/bmo_primitive.cc
  source/blender/blenloader/intern/versioning_300.cc
  source/blender/imbuf/intern/anim_movie.cc
  source/blender/imbuf/intern/format_psd.cc
  source/blender/editors/space_view3d/view3d_gizmo_armature.cc
  source/blender/editors/space_view3d/view3d_gizmo_camera.cc
  source/blender/blenkernel/intern/mask_evaluate.cc
  source/blender/blenkernel/intern/mball.cc
  source/blender/blenkernel/intern/geometry_component_pointcloud.cc
  source/blender/blenkernel/intern/action_bones.cc
  source/blender/blenkernel/intern/action_mirror.cc
  source/blender/bmesh/operators/bmo_mirror.cc
  source/blender/bmesh/operators/bmo_normals.cc
  source/blender/blenloader/intern/versioning_400.cc
  source/blender/editors/space_view3d/view3d_draw.cc
  source/blender/editors/space_view3d/view3d_edit.cc
  source/blender/blenkernel/intern/texture.cc
  source/blender/blenkernel/intern/tracking_detect.cc
  source/blender/blenkernel/intern/subdiv.cc
  source/blender/blenkernel/intern/subdiv_ccg.cc
  source/blender/blenkernel/intern/idprop_serialize.cc
  source/blender/blenkernel/intern/idprop_utils.cc
  source/blender/blenkernel/intern/bake_geometry_nodes_modifier_pack.cc
  source/blender/blenkernel/intern/bake_items.cc
  source/blender/bmesh/operators/bmo_join_triangles.cc
  source/blender/bmesh/operators/bmo_mesh_convert.cc
  source/blender/blenloader/intern/versioning_defaults.cc
  source/blender/blenloader/intern/writefile.cc
  source/blender/asset_system/intern/asset_library_service.cc
  source/blender/blenkernel/intern/image_save.cc
  source/blender/blenkernel/intern/lattice_deform.cc
  source/blender/blenkernel/intern/geometry_component_mesh.cc
  source/blender/blenkernel/intern/bake_data_block_map.cc
  source/blender/blenkernel/intern/bake_geometry_nodes_modifier.cc
  source/blender/blenloader/intern/readblenentry.cc
  source/blender/blenloader/intern/readfile_tempload.cc
  source/blender/blenkernel/intern/cpp_types.cc
  source/blender/blenkernel/intern/curve_convert.cc
  source/blender/blenkernel/intern/bake_items_socket.cc
  source/blender/blenkernel/intern/blender.cc
  source/blender/blenloader/intern/versioning_common.cc
  source/blender/blenloader/intern/versioning_dna.cc
  source/blender/blenkernel/intern/geometry_component_volume.cc
  source/blender/blenkernel/intern/geometry_fields.cc
  source/blender/blenkernel/intern/geometry_set.cc
  source/blender/blenkernel/intern/curve_legacy_convert.cc
  source/blender/blenkernel/intern/curve_nurbs.cc
  source/blender/blenkernel/intern/CCGSubSurf_util.cc
  source/blender/blenkernel/intern/action.cc
  source/blender/blenkernel/intern/collection.cc
  source/blender/bmesh/intern/bmesh_marking.cc
  source/blender/blenkernel/intern/constraint.cc
  source/blender/blenkernel/intern/collision.cc
  source/blender/blenkernel/intern/colorband.cc
  source/blender/blenkernel/intern/curve_deform.cc
  source/blender/blenkernel/intern/curve_poly.cc
  source/blender/blenkernel/intern/curve_to_mesh_convert.cc
  source/blender/blenkernel/intern/curveprofile.cc
  source/blender/blenkernel/intern/compute_contexts.cc
  source/blender/blenkernel/intern/curve_decimate.cc
)

function(ptf_collect_targets dir out)
  get_property(targets DIRECTORY "${dir}" PROPERTY BUILDSYSTEM_TARGETS)
  get_property(subdirs DIRECTORY "${dir}" PROPERTY SUBDIRECTORIES)
  foreach(sub IN LISTS subdirs)
    ptf_collect_targets("${sub}" sub_targets)
    list(APPEND targets ${sub_targets})
  endforeach()
  set(${out} ${targets} PARENT_SCOPE)
endfunction()

function(ptf_unity_build)
  set(skip_abs)
  foreach(f IN LISTS ptf_unity_skip)
    list(APPEND skip_abs "${CMAKE_SOURCE_DIR}/${f}")
  endforeach()
  ptf_collect_targets("${CMAKE_SOURCE_DIR}" all_targets)
  set(count 0)
  foreach(target IN LISTS all_targets)
    set(wanted FALSE)
    foreach(pattern IN LISTS ptf_unity_targets)
      if(target MATCHES "^${pattern}$")
        set(wanted TRUE)
      endif()
    endforeach()
    get_target_property(type ${target} TYPE)
    get_target_property(already ${target} UNITY_BUILD)
    if(NOT wanted OR already OR NOT type MATCHES "^(STATIC|SHARED|MODULE|OBJECT)_LIBRARY$")
      continue()
    endif()
    # A file's diagnostic pragmas (string_utf8.cc, MOD_solidify.cc make warnings errors) stay in
    # that file.
    set_target_properties(${target} PROPERTIES
      UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${ptf_unity_batch_size}
      UNITY_BUILD_CODE_BEFORE_INCLUDE "#pragma GCC diagnostic push"
      UNITY_BUILD_CODE_AFTER_INCLUDE "#pragma GCC diagnostic pop")
    get_target_property(sources ${target} SOURCES)
    get_target_property(source_dir ${target} SOURCE_DIR)
    foreach(s IN LISTS sources)
      get_filename_component(abs "${s}" ABSOLUTE BASE_DIR "${source_dir}")
      if(abs IN_LIST skip_abs)
        set_source_files_properties("${abs}" TARGET_DIRECTORY ${target}
          PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
      endif()
    endforeach()
    math(EXPR count "${count} + 1")
  endforeach()
  message(STATUS "ptframes: unity builds for ${count} of Blender's libraries")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL ptf_unity_build)
