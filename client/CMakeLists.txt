add_executable(radiosity radiosity_main.cc)
target_link_libraries(radiosity PRIVATE radiosity_engine CLI11::CLI11 radiosity_warnings)
