# The examples, inside the client's build or on their own against an installed client:
#   cmake -S clients/cpp/examples -B build-examples -DCMAKE_PREFIX_PATH=/usr/local
cmake_minimum_required(VERSION 3.16)
project(UndistortClientExamples LANGUAGES CXX)
if(NOT TARGET UndistortClient::undistort_client)
    find_package(UndistortClient 1 REQUIRED)
endif()
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
foreach(name undistort_remap undistort_points)
    add_executable(${name} ${name}.cpp)
    target_link_libraries(${name} PRIVATE UndistortClient::undistort_client opencv_imgproc opencv_imgcodecs)
    install(TARGETS ${name} RUNTIME DESTINATION bin)
endforeach()
