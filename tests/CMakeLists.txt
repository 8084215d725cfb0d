find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

# Service tests live in their own folder, owned by the service's build.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/service/CMakeLists.txt AND TARGET radiosity_service)
  add_subdirectory(service)
endif()
