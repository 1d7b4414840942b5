# Soil kernel: core library (no Python), pybind11 module, C++ unit tests.

set(RTDSST_KERNEL_SOURCES
    src/command_governor.cpp
    src/discretisation.cpp
    src/hysteretic_stepper.cpp
    src/modal_structure.cpp
    src/plant_step.cpp
    src/sdof_recurrence.cpp
    src/state_space_kernel.cpp
    src/validation.cpp)
list(TRANSFORM RTDSST_KERNEL_SOURCES PREPEND "${CMAKE_CURRENT_SOURCE_DIR}/")

function(rtdsst_kernel_settings target)
  target_include_directories(${target} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/include")
  target_link_libraries(${target} PRIVATE Eigen3::Eigen)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
    if(RTDSST_NATIVE)
      target_compile_options(${target} PRIVATE -march=native)
      if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
        # GCC 12 false positives inside its own AVX-512 intrinsics headers.
        target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized)
      endif()
    endif()
  elseif(MSVC)
    target_compile_options(${target} PRIVATE /W4)
  endif()
endfunction()

if(RTDSST_BUILD_PYTHON)
  add_library(rtdsst_soil_kernel_core STATIC ${RTDSST_KERNEL_SOURCES})
  rtdsst_kernel_settings(rtdsst_soil_kernel_core)
  target_include_directories(rtdsst_soil_kernel_core PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include")
  target_link_libraries(rtdsst_soil_kernel_core PUBLIC Eigen3::Eigen)
  set_target_properties(rtdsst_soil_kernel_core PROPERTIES POSITION_INDEPENDENT_CODE ON)

  # NO_EXTRAS: no LTO (slow links on every editable rebuild, no gain: the hot loop is one TU).
  pybind11_add_module(_soil_kernel MODULE NO_EXTRAS python/module.cpp)
  rtdsst_kernel_settings(_soil_kernel)
  target_link_libraries(_soil_kernel PRIVATE rtdsst_soil_kernel_core)
  install(TARGETS _soil_kernel LIBRARY DESTINATION rtdsst)
endif()

if(RTDSST_BUILD_TESTS)
  # The core sources are compiled again here with EIGEN_RUNTIME_NO_MALLOC (in every
  # translation unit, for one definition), so the test can forbid heap use in step().
  add_executable(test_soil_kernel tests/test_soil_kernel.cpp ${RTDSST_KERNEL_SOURCES})
  rtdsst_kernel_settings(test_soil_kernel)
  target_compile_definitions(test_soil_kernel PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(test_soil_kernel PRIVATE -UNDEBUG)  # keep Eigen's malloc assert
  elseif(MSVC)
    target_compile_options(test_soil_kernel PRIVATE /UNDEBUG)
  endif()
  add_test(NAME soil_kernel_unit COMMAND test_soil_kernel)
endif()

# The governor and the plant step must round exactly as the Python they replaced
# (tests compare bit for bit): no fused multiply-adds there, whatever -march says.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set_source_files_properties(src/command_governor.cpp src/plant_step.cpp
                              PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
endif()
