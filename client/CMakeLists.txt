add_executable(radiosity radiosity_main.cc local_commands.cc)
target_include_directories(radiosity PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(radiosity PRIVATE radiosity_engine CLI11::CLI11 radiosity_warnings)
