// File: tests/service/test_pch.cc
// The one source of radiosity_service_test_pch (tests/service/CMakeLists.txt), the target
// whose precompiled headers every service suite reuses. It compiles to nothing.
