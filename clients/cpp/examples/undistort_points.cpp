// undistort_points URL CAMERA [--distort] [--normalized] [--alpha A] [--width W --height H]
//                  [--token T] < points
// Points over HTTP: "u v" lines on stdin, the undistorted (or, with --distort, distorted)
// points on stdout as "u v" lines ("nan nan" where a point has no valid image).
// Exit 0 done, 1 the service refused or could not be reached, 2 bad usage.
#include <undistort/client.hpp>

#include "arguments.hpp"

#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
    std::vector<std::string> pos;
    undistort::PointsRequest request;
    std::string token;
    bool distort = false;
    try {
        pos = examples::parse_arguments(argc, argv, [&](const std::string& a, auto value) {
            if (a == "--distort") distort = true;
            else if (a == "--normalized") request.units = "normalized";
            else if (a == "--alpha") request.alpha = std::stod(value());
            else if (a == "--width") request.width = std::stoi(value());
            else if (a == "--height") request.height = std::stoi(value());
            else if (a == "--token") token = value();
            else return false;
            return true;
        });
        if (pos.size() != 2) throw std::invalid_argument("expected URL CAMERA");
    } catch (const std::exception& e) {
        std::cerr << "undistort_points: " << e.what() << "\n"
                  << "usage: undistort_points URL CAMERA [--distort] [--normalized] [--alpha A]"
                     " [--width W --height H] [--token T] < points\n";
        return 2;
    }
    std::vector<cv::Point2d> points;
    double u, v;
    while (std::cin >> u >> v) points.emplace_back(u, v);
    try {
        undistort::Client client(pos[0], token);
        undistort::Points out = distort ? client.distort_points(pos[1], points, request)
                                        : client.undistort_points(pos[1], points, request);
        for (const auto& p : out.points) std::printf("%.17g %.17g\n", p.x, p.y);
    } catch (const undistort::Error& e) {
        std::cerr << "undistort_points: error: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
