// File: tests/engine/test_pch.cc
// The one source of radiosity_engine_test_pch (tests/engine/CMakeLists.txt), the target
// whose precompiled headers every engine test reuses. It compiles to nothing.
