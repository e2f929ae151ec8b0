# daqp's C solver from the sources of the pinned release (the same version as the Python daqp the reference
# core uses, so that both cores solve with the same code). pip fetches the sdist by name; its SHA256 is checked.
set(DAQP_VERSION 0.11.0)
set(DAQP_SHA256 2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920)
set(DAQP_DL "${CMAKE_BINARY_DIR}/_daqp")
set(DAQP_SDIST "${DAQP_DL}/daqp-${DAQP_VERSION}.tar.gz")
if(NOT EXISTS "${DAQP_SDIST}")
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m pip download "daqp==${DAQP_VERSION}" --no-deps --no-binary :all:
            --disable-pip-version-check -q -d "${DAQP_DL}"
    RESULT_VARIABLE daqp_rc)
  if(NOT daqp_rc EQUAL 0 OR NOT EXISTS "${DAQP_SDIST}")
    message(FATAL_ERROR "orbit-teleop core: could not fetch the daqp ${DAQP_VERSION} sources with pip "
                        "(pip download daqp==${DAQP_VERSION} --no-binary :all:)")
  endif()
endif()
file(SHA256 "${DAQP_SDIST}" daqp_sha)
if(NOT daqp_sha STREQUAL DAQP_SHA256)
  file(REMOVE "${DAQP_SDIST}")
  message(FATAL_ERROR "orbit-teleop core: daqp-${DAQP_VERSION}.tar.gz has SHA256 ${daqp_sha}, expected ${DAQP_SHA256}")
endif()
set(DAQP_SRC "${DAQP_DL}/daqp-${DAQP_VERSION}/csrc")
if(NOT EXISTS "${DAQP_SRC}/src/daqp.c")
  file(ARCHIVE_EXTRACT INPUT "${DAQP_SDIST}" DESTINATION "${DAQP_DL}")
endif()
set(daqp_files api avi auxiliary bnb daqp daqp_prox eq_elim factorization hierarchical presolve utils)
list(TRANSFORM daqp_files PREPEND "${DAQP_SRC}/src/")
list(TRANSFORM daqp_files APPEND ".c")
add_library(daqp_c STATIC ${daqp_files})
target_include_directories(daqp_c PUBLIC "${DAQP_SRC}/include")
# The flags of daqp's own Python extension (its setup.py), so that both cores run the same arithmetic.
target_compile_options(daqp_c PRIVATE -O3 -fassociative-math -fno-signed-zeros -fno-trapping-math)
target_compile_definitions(daqp_c PUBLIC PROFILING)
target_link_libraries(daqp_c PUBLIC m)
