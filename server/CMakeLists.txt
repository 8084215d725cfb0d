# The radiosity engine: scenes, ray casting, walks, estimators. No gRPC or protobuf here.
# glTF input (Debian's libtinygltf, which links its own JSON parser and libstb) and EXR
# output (OpenEXR 3) are the engine's only, so they are found here.
find_package(TinyGLTF CONFIG REQUIRED)
find_package(OpenEXR 3 CONFIG REQUIRED)
add_library(radiosity_engine STATIC
  engine/accumulator.cc
  engine/bench.cc
  engine/builtin_scenes.cc
  engine/checkpoint.cc
  engine/displayed_error.cc
  engine/element_output.cc
  engine/elements.cc
  engine/embree_ray_caster.cc
  engine/exr_writer.cc
  engine/gltf_loader.cc
  engine/gltf_writer.cc
  engine/linear_solve.cc
  engine/obj_loader.cc
  engine/output.cc
  engine/progressive_solve.cc
  engine/region.cc
  engine/scene.cc
  engine/scene_analysis.cc
  engine/scene_grouping.cc
  engine/sobol.cc
  engine/solve_checkpoint.cc
  engine/solver.cc
  engine/sparse_form_factors.cc
  engine/survival.cc
  engine/variance_prediction.cc
  engine/walk.cc
)
target_include_directories(radiosity_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_features(radiosity_engine PUBLIC cxx_std_20)
target_link_libraries(radiosity_engine
  PUBLIC TBB::tbb
  PRIVATE embree tinyobjloader::tinyobjloader spdlog::spdlog PkgConfig::STB radiosity_warnings
          TinyGLTF::TinyGLTF OpenEXR::OpenEXR)

# The fuzz build's coverage feedback (-fsanitize=fuzzer-no-link, top-level CMakeLists.txt)
# is for the code the harnesses feed (tests/fuzz). The walks, the sums and the linear
# algebra are not of it (the only input they read is a checkpoint's, which no harness makes;
# checkpoint_test damages those), and its counters and comparison hooks in their inner loops
# made the ASan suite's walk-bound tests about 1.6 times slower
# (Estimators.ClosedBoxDoesNotLeak 19.3 s against 11.8 s).
if(RADIOSITY_FUZZ)
  set_source_files_properties(
    engine/walk.cc engine/accumulator.cc engine/embree_ray_caster.cc engine/sobol.cc
    engine/elements.cc engine/displayed_error.cc engine/sparse_form_factors.cc
    engine/linear_solve.cc engine/variance_prediction.cc
    PROPERTIES COMPILE_OPTIONS -fno-sanitize=fuzzer-no-link)
endif()

# The gRPC service over the engine, and the radiosity-server binary.
add_subdirectory(service)
