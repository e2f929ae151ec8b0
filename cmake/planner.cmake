# The planner's compiled model (app/planner/_planner_core.cpp, reduced.cpp): the reduced model's knots as Crocoddyl
# action models and BoxFDDP, against the crocoddyl 3.1.0 wheel's headers and CMake config (requirements-nodeps.lock:
# the release that links the locked Pinocchio 3.8.0). Its config also finds Pinocchio, example-robot-data and Boost
# (filesystem, serialization), all in the venv's cmeel.prefix.
if(NOT EXISTS "${ORBIT_CMEEL}/lib/cmake/crocoddyl/crocoddylConfig.cmake")
  message(FATAL_ERROR "orbit-teleop planner: crocoddyl's CMake config is missing from ${ORBIT_CMEEL}: install "
                      "requirements-nodeps.lock (pip install --no-deps -r requirements-nodeps.lock)")
endif()
find_package(crocoddyl CONFIG REQUIRED)

orbit_add_module(_planner_core app/planner app/planner/_planner_core.cpp app/planner/reduced.cpp
                  app/planner/image_goal.cpp)
target_link_libraries(_planner_core PRIVATE crocoddyl::crocoddyl)
