# The undistort C++ client: one library (one source file), installable with
#   cmake -S clients/cpp -B build && cmake --build build && cmake --install build --prefix /usr/local
# after which a project finds it with find_package(UndistortClient) and links
# UndistortClient::undistort_client. Needs OpenCV (core) and libcurl
# (Debian: libopencv-dev libcurl4-openssl-dev).
cmake_minimum_required(VERSION 3.16)
project(UndistortClient VERSION 1.0.0 LANGUAGES CXX)

option(UNDISTORT_BUILD_EXAMPLES "build undistort_remap and undistort_points" ON)

find_package(OpenCV REQUIRED COMPONENTS core)
find_package(CURL REQUIRED)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

add_library(undistort_client src/client.cpp)
add_library(UndistortClient::undistort_client ALIAS undistort_client)
target_compile_features(undistort_client PUBLIC cxx_std_17)
target_include_directories(undistort_client PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(undistort_client PUBLIC opencv_core PRIVATE CURL::libcurl)
set_target_properties(undistort_client PROPERTIES POSITION_INDEPENDENT_CODE ON)

install(TARGETS undistort_client EXPORT UndistortClientTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT UndistortClientTargets NAMESPACE UndistortClient::
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/UndistortClient)
configure_package_config_file(cmake/UndistortClientConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/UndistortClientConfig.cmake
    INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/UndistortClient)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/UndistortClientConfigVersion.cmake
    COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/UndistortClientConfig.cmake
    ${CMAKE_CURRENT_BINARY_DIR}/UndistortClientConfigVersion.cmake
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/UndistortClient)

if(UNDISTORT_BUILD_EXAMPLES)
    add_subdirectory(examples)
endif()
