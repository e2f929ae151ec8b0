# The compiled core (issue 12): nanobind modules built against the venv's pip-installed Pinocchio and coal, and
# the daqp C solver from the pinned daqp release's sources, fetched by pip at configure time (never copied here).
# Built by scikit-build-core from pyproject.toml: `pip install --no-build-isolation -e .` (the Makefile does it).
cmake_minimum_required(VERSION 3.18...3.31)
project(orbit_teleop_core LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)

# The venv's site-packages: Pinocchio, coal, Eigen and the urdfdom headers come as cmeel wheels under cmeel.prefix.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])"
  OUTPUT_VARIABLE ORBIT_SITE OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
set(ORBIT_CMEEL "${ORBIT_SITE}/cmeel.prefix")
foreach(dir "${ORBIT_CMEEL}/include/pinocchio" "${ORBIT_CMEEL}/include/coal" "${ORBIT_CMEEL}/include/eigen3"
            "${ORBIT_CMEEL}/include/urdfdom_headers")
  if(NOT EXISTS "${dir}")
    message(FATAL_ERROR "orbit-teleop core: ${dir} is missing: install the lock first "
                        "(pip install -r requirements.lock: pin, coal, cmeel-eigen, cmeel-urdfdom-headers)")
  endif()
endforeach()
list(PREPEND CMAKE_PREFIX_PATH "${ORBIT_CMEEL}" "${ORBIT_CMEEL}/lib/urdfdom/cmake"
     "${ORBIT_CMEEL}/lib/urdfdom_headers/cmake")

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE nb_rc)
if(NOT nb_rc EQUAL 0)
  message(FATAL_ERROR "orbit-teleop core: nanobind is missing from ${Python_EXECUTABLE} (it is in requirements.lock)")
endif()
find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)
find_package(coal CONFIG REQUIRED)

include(cmake/daqp.cmake)

# The model layer every module shares (app/model/*.cpp, beside the Python they mirror): the one model loader and the
# one capsule structure.
add_library(orbit_model STATIC app/model/robot_model.cpp app/model/capsules.cpp)
target_include_directories(orbit_model PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_definitions(orbit_model PUBLIC COAL_DISABLE_HPP_FCL_WARNINGS)
target_link_libraries(orbit_model PUBLIC pinocchio::pinocchio coal::coal)
set_target_properties(orbit_model PROPERTIES CXX_VISIBILITY_PRESET hidden)

# orbit_add_module(<target> <package dir, e.g. app/control> <sources...>): one nanobind module linked against
# the model layer, Pinocchio, coal and daqp, installed beside the Python it mirrors (import name app.<...>.<target>).
# NOMINSIZE everywhere, or nanobind builds the Eigen/Pinocchio code with -Os.
function(orbit_add_module target dest)
  nanobind_add_module(${target} NB_STATIC NOMINSIZE ${ARGN})
  target_link_libraries(${target} PRIVATE orbit_model daqp_c)
  # The shared libraries stay in the venv's cmeel.prefix: point the loader there (the module is built for this venv).
  set_target_properties(${target} PROPERTIES INSTALL_RPATH "${ORBIT_CMEEL}/lib" BUILD_RPATH "${ORBIT_CMEEL}/lib")
  install(TARGETS ${target} LIBRARY DESTINATION "${dest}")
endfunction()

# The controller (app/control/controller.py and the units it is made of).
orbit_add_module(_core app/control app/control/_core.cpp app/control/controller.cpp app/control/hierarchy.cpp)

# The kinematic simulation's base solve (app/sim/kinematic.py).
orbit_add_module(_sim_core app/sim app/sim/_sim_core.cpp app/sim/kinematic.cpp)

# The runner's per-step bookkeeping (app/runner/metrics.py).
orbit_add_module(_metrics_core app/runner app/runner/_metrics_core.cpp app/runner/metrics.cpp)
include(cmake/planner.cmake)
