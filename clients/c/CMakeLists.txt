cmake_minimum_required(VERSION 3.13)
project(shapedb VERSION 0.1.0 DESCRIPTION "shapedb C client: geometry protocol v1 and HTTP client" LANGUAGES C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SHAPEDB_BUILD_TESTS "Build the tests (ctest)" ON)
option(SHAPEDB_BUILD_EXAMPLES "Build the example program" ON)
option(SHAPEDB_BUILD_BENCH "Build the benchmark program" ON)
set(SHAPEDB_VECTORS_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../../tests/vectors" CACHE PATH "Shared protocol test vectors")

include(GNUInstallDirs)
find_package(CURL REQUIRED)

# msgpack-c: Debian 12 ships the CMake package "msgpack" with target msgpackc
# (newer upstream: "msgpack-c" / msgpack-c); fall back to pkg-config.
find_package(msgpack CONFIG QUIET)
find_package(msgpack-c CONFIG QUIET)
if(TARGET msgpackc)
  set(SHAPEDB_MSGPACK msgpackc)
elseif(TARGET msgpack-c)
  set(SHAPEDB_MSGPACK msgpack-c)
else()
  find_package(PkgConfig REQUIRED)
  pkg_search_module(MSGPACK REQUIRED IMPORTED_TARGET msgpack-c msgpack)
  set(SHAPEDB_MSGPACK PkgConfig::MSGPACK)
endif()

# No FMA contraction: the cell classification must round like the reference.
# -fno-math-errno: sqrt may vectorize (errno is never read; results are unchanged).
set(SHAPEDB_C_FLAGS -Wall -Wextra -Wpedantic -ffp-contract=off -fno-math-errno)

set(SHAPEDB_SOURCES
  # protocol (no transport)
  src/ctx.c src/workspace.c src/mesh.c src/topology.c src/eig.c src/sampling.c src/frames.c src/grid.c
  src/descriptor.c src/distance.c src/mpk.c src/wire.c src/blob.c
  # service messages, then the transport (libcurl)
  src/api.c src/http.c)

add_library(shapedb_obj OBJECT ${SHAPEDB_SOURCES})
set_target_properties(shapedb_obj PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
target_include_directories(shapedb_obj PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_options(shapedb_obj PRIVATE ${SHAPEDB_C_FLAGS})
target_compile_definitions(shapedb_obj PRIVATE SHAPEDB_BUILDING)
target_link_libraries(shapedb_obj PUBLIC CURL::libcurl ${SHAPEDB_MSGPACK})

add_library(shapedb SHARED $<TARGET_OBJECTS:shapedb_obj>)
add_library(shapedb_static STATIC $<TARGET_OBJECTS:shapedb_obj>)
foreach(t shapedb shapedb_static)
  target_include_directories(${t} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_link_libraries(${t} PRIVATE CURL::libcurl ${SHAPEDB_MSGPACK} m)
endforeach()
set_target_properties(shapedb PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  C_VISIBILITY_PRESET default)
set_target_properties(shapedb_static PROPERTIES OUTPUT_NAME shapedb)

configure_file(shapedb.pc.in ${CMAKE_CURRENT_BINARY_DIR}/shapedb.pc @ONLY)
install(TARGETS shapedb shapedb_static
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES include/shapedb.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/shapedb.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

if(SHAPEDB_BUILD_EXAMPLES OR SHAPEDB_BUILD_TESTS OR SHAPEDB_BUILD_BENCH)
  add_library(shapedb_obj_reader STATIC examples/obj_reader.c)
  target_include_directories(shapedb_obj_reader PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/examples)
  target_compile_options(shapedb_obj_reader PRIVATE ${SHAPEDB_C_FLAGS})
endif()

if(SHAPEDB_BUILD_EXAMPLES)
  add_executable(shapedb_query examples/shapedb_query.c)
  target_compile_options(shapedb_query PRIVATE ${SHAPEDB_C_FLAGS})
  target_link_libraries(shapedb_query PRIVATE shapedb_static shapedb_obj_reader)
  install(TARGETS shapedb_query RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()

if(SHAPEDB_BUILD_BENCH)
  add_executable(shapedb_bench bench/bench_describe.c)
  target_compile_options(shapedb_bench PRIVATE ${SHAPEDB_C_FLAGS})
  # The bench reports a per-phase breakdown, so it reaches internal functions.
  target_include_directories(shapedb_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(shapedb_bench PRIVATE shapedb_static shapedb_obj_reader CURL::libcurl ${SHAPEDB_MSGPACK} m)
endif()

if(SHAPEDB_BUILD_TESTS)
  enable_testing()
  # Tests link the objects directly so they can reach internal functions.
  add_library(shapedb_testlib STATIC $<TARGET_OBJECTS:shapedb_obj> tests/testutil.c tests/meshgen.c)
  target_include_directories(shapedb_testlib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
    ${CMAKE_CURRENT_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  target_compile_options(shapedb_testlib PRIVATE ${SHAPEDB_C_FLAGS})
  target_link_libraries(shapedb_testlib PUBLIC CURL::libcurl ${SHAPEDB_MSGPACK} m)
  foreach(name vectors wire mesh api obj live fastpath)
    add_executable(test_${name} tests/test_${name}.c)
    target_compile_options(test_${name} PRIVATE ${SHAPEDB_C_FLAGS})
    target_link_libraries(test_${name} PRIVATE shapedb_testlib shapedb_obj_reader)
  endforeach()
  add_test(NAME vectors COMMAND test_vectors ${SHAPEDB_VECTORS_DIR})
  add_test(NAME wire COMMAND test_wire ${SHAPEDB_VECTORS_DIR})
  add_test(NAME mesh COMMAND test_mesh)
  add_test(NAME api COMMAND test_api)
  add_test(NAME obj COMMAND test_obj)
  add_test(NAME fastpath COMMAND test_fastpath)
  add_test(NAME live COMMAND test_live ${SHAPEDB_VECTORS_DIR})
  set_tests_properties(live PROPERTIES SKIP_RETURN_CODE 77)
  # The installed header alone must compile as C99 and as C++ would see it.
  add_executable(test_header tests/test_header.c)
  target_compile_options(test_header PRIVATE ${SHAPEDB_C_FLAGS})
  target_link_libraries(test_header PRIVATE shapedb)
  add_test(NAME header COMMAND test_header)
  if(SHAPEDB_BUILD_EXAMPLES)
    add_executable(test_query_cli tests/test_query_cli.c)
    target_compile_options(test_query_cli PRIVATE ${SHAPEDB_C_FLAGS})
    target_link_libraries(test_query_cli PRIVATE shapedb_testlib)
    file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/query_cli)
    add_test(NAME query_cli COMMAND test_query_cli $<TARGET_FILE:shapedb_query>
      WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/query_cli)
  endif()
endif()
