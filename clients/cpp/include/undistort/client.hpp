// undistort C++ client: remap tables for cv::remap from an undistort service, kept in an
// atomic, self-checking disk cache that carries a line through an outage of the service.
// One header, one source file; needs OpenCV (core) and libcurl. See docs/service.md.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace undistort {

// An error answer of the service ("error" and "detail" of its JSON body, and the HTTP
// status), or a failure of the client itself (status 0: "unreachable", "invalid_maps", ...).
class Error : public std::runtime_error {
public:
    Error(int status, std::string error, std::string detail);
    int status() const { return status_; }
    const std::string& error() const { return error_; }
    const std::string& detail() const { return detail_; }

private:
    int status_;
    std::string error_, detail_;
};

// The service could not be reached (connection refused, timeout, a cut transfer, a 5xx)
// and no verified cached maps of the request were there to fall back on.
class UnreachableError : public Error {
public:
    using Error::Error;
};

// A maps file (body or cache entry) that is torn, corrupted or not the format.
class FormatError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

enum class MapType { Float32, Fixed16 };
const char* to_string(MapType type);

// Where maps() found the tables.
enum class Source {
    Server,       // downloaded (200)
    Revalidated,  // the cached copy, confirmed by the server (304 Not Modified)
    Offline,      // the cached copy, the server being unreachable (see Maps::warning)
};
const char* to_string(Source source);

struct MapsRequest {
    int width = 0, height = 0;    // 0: the profile's image size
    std::optional<double> alpha;  // free scaling in [0, 1]; none: keep the camera matrix
    MapType map_type = MapType::Float32;
    std::string direction = "undistort";  // or "distort"
    std::optional<int> version;           // none: the active profile version
};

// Tables ready for cv::remap(src, dst, map1, map2, interpolation), and what they are.
struct Maps {
    cv::Mat map1, map2;  // float32: CV_32FC1 x and y; fixed16: CV_16SC2 and CV_16UC1
    cv::Matx33d camera_matrix;  // the new camera matrix of the corrected image
    cv::Rect roi;               // every pixel inside is valid
    MapType map_type = MapType::Float32;
    std::string direction;
    std::optional<double> alpha;
    int profile_version = 0;
    std::string etag;
    Source source = Source::Server;
    std::string warning;  // set when served from the cache during an outage
};

// Points of a camera, NaN where a point has no valid image, with the matrix of their pixels.
struct Points {
    std::vector<cv::Point2d> points;
    std::vector<bool> valid;
    cv::Matx33d camera_matrix;
};

struct PointsRequest {
    std::string units = "pixels";  // undistort: output pixels|normalized; distort: input
    std::optional<double> alpha;   // the frame of the maps with this alpha
    int width = 0, height = 0;     // 0: the profile's
    std::optional<int> version;
};

struct Options {
    long timeout_ms = 30000;         // per request (connecting: at most 5 s of it)
    bool offline_fallback = true;    // serve verified cached maps while the server is down
    // Called with the warning when cached maps are served during an outage (default: stderr).
    std::function<void(const std::string&)> on_warning;
};

// The binary maps format (docs/maps.md, "The binary maps format"): decode a complete file,
// its CRC-32 verified. Throws FormatError.
Maps decode_maps(const std::string& body);
std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc = 0);

class Client {
public:
    // url: e.g. "http://127.0.0.1:8000"; token: bearer token ("" for none);
    // cache_dir: where maps are kept between runs ("" for none; created when needed).
    Client(std::string url, std::string token = "", std::string cache_dir = "",
           Options options = {});
    ~Client();
    Client(const Client&) = delete;
    Client& operator=(const Client&) = delete;

    // The maps of a camera, revalidated by ETag against the cache. Throws Error (401, 403,
    // 404, 422: never answered from the cache) or UnreachableError.
    Maps maps(const std::string& camera, const MapsRequest& request = {});

    Points undistort_points(const std::string& camera, const std::vector<cv::Point2d>& points,
                            const PointsRequest& request = {});
    Points distort_points(const std::string& camera, const std::vector<cv::Point2d>& points,
                          const PointsRequest& request = {});

    // The cache file of a request ("" without a cache dir).
    std::string cache_path(const std::string& camera, const MapsRequest& request) const;

private:
    struct Impl;
    Impl* impl_;
    Points points(const std::string& route, const std::string& units_field,
                  const std::string& camera, const std::vector<cv::Point2d>& points,
                  const PointsRequest& request);
};

}  // namespace undistort
