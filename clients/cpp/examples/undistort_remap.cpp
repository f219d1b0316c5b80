// undistort_remap URL CAMERA IN OUT [--alpha A] [--map-type float32|fixed16]
//                 [--width W --height H] [--token T] [--cache-dir D] [--no-offline]
// Fetch a camera's maps from an undistort service (kept in D between runs), correct the
// image IN with cv::remap (bilinear, black border) and write OUT. Says on stderr where the
// maps came from: the server, the cache revalidated (304), or the cache while the server
// was unreachable. Exit 0 done, 1 the service refused or could not be reached, 2 bad usage.
#include <undistort/client.hpp>

#include "arguments.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

namespace {

int usage(const std::string& why) {
    std::cerr << "undistort_remap: " << why << "\n"
              << "usage: undistort_remap URL CAMERA IN OUT [--alpha A] [--map-type float32|fixed16]\n"
                 "       [--width W --height H] [--token T] [--cache-dir D] [--no-offline]\n";
    return 2;
}

}  // namespace

int main(int argc, char** argv) {
    std::vector<std::string> pos;
    undistort::MapsRequest request;
    std::string token, cache_dir;
    undistort::Options options;
    try {
        pos = examples::parse_arguments(argc, argv, [&](const std::string& a, auto value) {
            if (a == "--alpha") request.alpha = std::stod(value());
            else if (a == "--map-type") {
                std::string t = value();
                if (t == "float32") request.map_type = undistort::MapType::Float32;
                else if (t == "fixed16") request.map_type = undistort::MapType::Fixed16;
                else throw std::invalid_argument("--map-type must be float32 or fixed16, not " + t);
            } else if (a == "--width") request.width = std::stoi(value());
            else if (a == "--height") request.height = std::stoi(value());
            else if (a == "--token") token = value();
            else if (a == "--cache-dir") cache_dir = value();
            else if (a == "--no-offline") options.offline_fallback = false;
            else return false;
            return true;
        });
    } catch (const std::exception& e) {
        return usage(e.what());
    }
    if (pos.size() != 4) return usage("expected URL CAMERA IN OUT");
    if ((request.width > 0) != (request.height > 0)) return usage("give --width and --height together");
    cv::Mat raw = cv::imread(pos[2], cv::IMREAD_UNCHANGED);
    if (raw.empty()) {
        std::cerr << "undistort_remap: cannot read the image " << pos[2] << "\n";
        return 2;
    }
    if (request.width == 0) {  // the maps of the image's own size
        request.width = raw.cols;
        request.height = raw.rows;
    } else if (request.width != raw.cols || request.height != raw.rows) {
        std::cerr << "undistort_remap: " << pos[2] << " is " << raw.cols << "x" << raw.rows
                  << " but the maps asked for are " << request.width << "x" << request.height << "\n";
        return 2;
    }
    options.on_warning = [](const std::string& w) { std::cerr << "undistort_remap: warning: " << w << "\n"; };
    try {
        undistort::Client client(pos[0], token, cache_dir, options);
        undistort::Maps maps = client.maps(pos[1], request);
        switch (maps.source) {
            case undistort::Source::Server:
                std::cerr << "maps: downloaded from the server";
                break;
            case undistort::Source::Revalidated:
                std::cerr << "maps: from the cache, revalidated by the server (304 Not Modified)";
                break;
            case undistort::Source::Offline:
                std::cerr << "maps: from the cache, the server is unreachable";
                break;
        }
        std::cerr << " (profile version " << maps.profile_version << ", ETag " << maps.etag << ", "
                  << undistort::to_string(maps.map_type) << " " << maps.map1.cols << "x" << maps.map1.rows << ")\n";
        cv::Mat out;
        cv::remap(raw, out, maps.map1, maps.map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
        if (!cv::imwrite(pos[3], out)) {
            std::cerr << "undistort_remap: cannot write " << pos[3] << "\n";
            return 1;
        }
    } catch (const undistort::Error& e) {
        std::cerr << "undistort_remap: error: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
