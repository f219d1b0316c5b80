// The undistort C++ client (include/undistort/client.hpp): HTTP with libcurl, the binary
// maps format, the disk cache, and a reader of the service's JSON answers.
#include "undistort/client.hpp"

#include <curl/curl.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <sstream>

namespace undistort {

Error::Error(int status, std::string error, std::string detail)
    : std::runtime_error((status ? std::to_string(status) + " " : std::string()) + error + ": " +
                         detail),
      status_(status), error_(std::move(error)), detail_(std::move(detail)) {}

const char* to_string(MapType type) { return type == MapType::Fixed16 ? "fixed16" : "float32"; }

const char* to_string(Source source) {
    switch (source) {
        case Source::Server: return "server";
        case Source::Revalidated: return "revalidated";
        default: return "offline";
    }
}

// -- the binary maps format --------------------------------------------------------------

std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc) {
    static const std::array<std::uint32_t, 256> table = [] {
        std::array<std::uint32_t, 256> t{};
        for (std::uint32_t i = 0; i < 256; ++i) {
            std::uint32_t c = i;
            for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
            t[i] = c;
        }
        return t;
    }();
    const auto* p = static_cast<const unsigned char*>(data);
    std::uint32_t c = ~crc;
    for (std::size_t i = 0; i < size; ++i) c = table[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
    return ~c;
}

namespace {

constexpr std::size_t kHeader = 256, kCrcAt = 16, kEtagAt = 192;
constexpr char kMagic[8] = {'U', 'N', 'D', 'M', 'A', 'P', 'S', '\0'};
constexpr const char* kMediaType = "application/vnd.undistort.maps";

template <class T> T read_at(const std::string& s, std::size_t off) {
    T v;
    std::memcpy(&v, s.data() + off, sizeof(T));  // the format is little-endian, as x86 and ARM
    return v;
}

std::string text_at(const std::string& s, std::size_t off, std::size_t n) {
    std::string t = s.substr(off, n);
    return t.substr(0, t.find('\0'));
}

}  // namespace

Maps decode_maps(const std::string& body) {
    if (body.size() < kHeader || std::memcmp(body.data(), kMagic, 8) != 0)
        throw FormatError("not a maps file (" + std::to_string(body.size()) + " bytes, no UNDMAPS header)");
    auto version = read_at<std::uint32_t>(body, 8), header = read_at<std::uint32_t>(body, 12);
    if (version != 1 || header != kHeader)
        throw FormatError("maps format version " + std::to_string(version) + " is not 1");
    auto n1 = read_at<std::uint64_t>(body, 40), n2 = read_at<std::uint64_t>(body, 48);
    if (body.size() != kHeader + n1 + n2)
        throw FormatError("torn maps file: " + std::to_string(body.size()) + " bytes, the header says " +
                          std::to_string(kHeader + n1 + n2));
    std::uint32_t crc = crc32(body.data(), kCrcAt);
    const std::uint32_t zero = 0;
    crc = crc32(&zero, 4, crc);
    crc = crc32(body.data() + kCrcAt + 4, body.size() - kCrcAt - 4, crc);
    if (crc != read_at<std::uint32_t>(body, kCrcAt))
        throw FormatError("corrupted maps file: its CRC-32 does not match");
    Maps m;
    m.profile_version = static_cast<int>(read_at<std::uint32_t>(body, 20));
    const int w = static_cast<int>(read_at<std::uint32_t>(body, 24));
    const int h = static_cast<int>(read_at<std::uint32_t>(body, 28));
    const int t1 = read_at<std::int32_t>(body, 32), t2 = read_at<std::int32_t>(body, 36);
    m.roi = cv::Rect(read_at<std::int32_t>(body, 56), read_at<std::int32_t>(body, 60),
                     read_at<std::int32_t>(body, 64), read_at<std::int32_t>(body, 68));
    for (int i = 0; i < 9; ++i) m.camera_matrix.val[i] = read_at<double>(body, 72 + 8 * i);
    const std::string type = text_at(body, 144, 16);
    m.direction = text_at(body, 160, 16);
    const double alpha = read_at<double>(body, 176);
    if (!std::isnan(alpha)) m.alpha = alpha;
    m.etag = text_at(body, kEtagAt, 64);
    if (type == "float32" && t1 == CV_32FC1 && t2 == CV_32FC1) m.map_type = MapType::Float32;
    else if (type == "fixed16" && t1 == CV_16SC2 && t2 == CV_16UC1) m.map_type = MapType::Fixed16;
    else throw FormatError("unknown map type '" + type + "'");
    m.map1.create(h, w, t1);
    m.map2.create(h, w, t2);
    if (m.map1.total() * m.map1.elemSize() != n1 || m.map2.total() * m.map2.elemSize() != n2)
        throw FormatError("table sizes do not fit " + type + " " + std::to_string(w) + "x" + std::to_string(h));
    std::memcpy(m.map1.data, body.data() + kHeader, n1);
    std::memcpy(m.map2.data, body.data() + kHeader + n1, n2);
    return m;
}

// -- the service's JSON answers (objects, arrays, strings, numbers, true/false/null) -----

namespace {

struct Json {
    enum Kind { Null, Bool, Number, String, Array, Object } kind = Null;
    bool b = false;
    double num = 0;
    std::string str;
    std::vector<Json> items;
    std::vector<std::pair<std::string, Json>> fields;

    const Json* get(const std::string& key) const {
        for (const auto& f : fields)
            if (f.first == key) return &f.second;
        return nullptr;
    }
};

class JsonReader {
public:
    explicit JsonReader(const std::string& s) : s_(s) {}
    Json document() {
        Json v = value();
        space();
        if (i_ != s_.size()) fail("trailing characters");
        return v;
    }

private:
    const std::string& s_;
    std::size_t i_ = 0;

    [[noreturn]] void fail(const char* what) {
        throw std::runtime_error(std::string("bad JSON at ") + std::to_string(i_) + ": " + what);
    }
    void space() { while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_; }
    bool take(char c) {
        space();
        if (i_ < s_.size() && s_[i_] == c) { ++i_; return true; }
        return false;
    }
    bool word(const char* w) {
        std::size_t n = std::strlen(w);
        if (s_.compare(i_, n, w) != 0) return false;
        i_ += n;
        return true;
    }
    Json value() {
        space();
        if (i_ >= s_.size()) fail("unexpected end");
        Json v;
        char c = s_[i_];
        if (c == '{') {
            ++i_;
            v.kind = Json::Object;
            if (take('}')) return v;
            do {
                space();
                std::string key = string();
                if (!take(':')) fail("expected ':'");
                v.fields.emplace_back(std::move(key), value());
            } while (take(','));
            if (!take('}')) fail("expected '}'");
        } else if (c == '[') {
            ++i_;
            v.kind = Json::Array;
            if (take(']')) return v;
            do v.items.push_back(value()); while (take(','));
            if (!take(']')) fail("expected ']'");
        } else if (c == '"') {
            v.kind = Json::String;
            v.str = string();
        } else if (word("true")) { v.kind = Json::Bool; v.b = true; }
        else if (word("false")) { v.kind = Json::Bool; }
        else if (word("null")) { v.kind = Json::Null; }
        else {
            const char* start = s_.c_str() + i_;
            char* end = nullptr;
            v.num = std::strtod(start, &end);
            if (end == start) fail("unexpected character");
            v.kind = Json::Number;
            i_ += static_cast<std::size_t>(end - start);
        }
        return v;
    }
    std::string string() {
        if (i_ >= s_.size() || s_[i_] != '"') fail("expected a string");
        ++i_;
        std::string out;
        while (i_ < s_.size() && s_[i_] != '"') {
            char c = s_[i_++];
            if (c != '\\') { out += c; continue; }
            if (i_ >= s_.size()) fail("unfinished escape");
            char e = s_[i_++];
            switch (e) {
                case 'n': out += '\n'; break;
                case 't': out += '\t'; break;
                case 'r': out += '\r'; break;
                case 'b': out += '\b'; break;
                case 'f': out += '\f'; break;
                case 'u': {
                    if (i_ + 4 > s_.size()) fail("short \\u escape");
                    unsigned cp = static_cast<unsigned>(std::stoul(s_.substr(i_, 4), nullptr, 16));
                    i_ += 4;
                    if (cp >= 0xD800 && cp < 0xDC00 && s_.compare(i_, 2, "\\u") == 0) {
                        unsigned lo = static_cast<unsigned>(std::stoul(s_.substr(i_ + 2, 4), nullptr, 16));
                        cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                        i_ += 6;
                    }
                    if (cp < 0x80) out += static_cast<char>(cp);
                    else if (cp < 0x800) { out += static_cast<char>(0xC0 | (cp >> 6)); out += static_cast<char>(0x80 | (cp & 0x3F)); }
                    else if (cp < 0x10000) { out += static_cast<char>(0xE0 | (cp >> 12)); out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F)); out += static_cast<char>(0x80 | (cp & 0x3F)); }
                    else { out += static_cast<char>(0xF0 | (cp >> 18)); out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F)); out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F)); out += static_cast<char>(0x80 | (cp & 0x3F)); }
                    break;
                }
                default: out += e;  // \" \\ \/
            }
        }
        if (i_ >= s_.size()) fail("unfinished string");
        ++i_;
        return out;
    }
};

// -- HTTP ----------------------------------------------------------------------------------

struct Response {
    long status = 0;
    std::string body;
    std::map<std::string, std::string> headers;  // names lower case
};

// A transfer that did not complete: refused, timed out, cut off mid-body.
struct TransportError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

std::size_t on_body(char* data, std::size_t size, std::size_t n, void* out) {
    static_cast<Response*>(out)->body.append(data, size * n);
    return size * n;
}

std::size_t on_header(char* data, std::size_t size, std::size_t n, void* out) {
    std::string line(data, size * n);
    auto colon = line.find(':');
    if (colon != std::string::npos) {
        std::string name = line.substr(0, colon), value = line.substr(colon + 1);
        for (auto& ch : name) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
        auto a = value.find_first_not_of(" \t"), b = value.find_last_not_of(" \t\r\n");
        static_cast<Response*>(out)->headers[name] = a == std::string::npos ? "" : value.substr(a, b - a + 1);
    }
    return size * n;
}

Error error_of(const Response& r) {
    try {
        Json body = JsonReader(r.body).document();
        const Json* e = body.get("error");
        const Json* d = body.get("detail");
        if (e && d && e->kind == Json::String) {
            std::string detail = d->kind == Json::String ? d->str : "(see the service's log)";
            return Error(static_cast<int>(r.status), e->str, detail);
        }
    } catch (const std::runtime_error&) {
    }
    return Error(static_cast<int>(r.status), "error", r.body.substr(0, 500));
}

std::string number(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
}

std::uint64_t fnv1a(const std::string& s) {
    std::uint64_t h = 1469598103934665603ull;
    for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
    return h;
}

std::string utc(std::time_t t) {
    char buf[32];
    std::tm tm{};
    gmtime_r(&t, &tm);
    std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S UTC", &tm);
    return buf;
}

bool read_file(const std::string& path, std::string& out) {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    std::ostringstream ss;
    ss << f.rdbuf();
    out = ss.str();
    return true;
}

// Write the whole entry to a temporary file, flush it to disk, then rename it over the entry:
// a reader sees the old file or the new one, never a mixture.
void write_atomically(const std::string& dir, const std::string& path, const std::string& data) {
    static std::atomic<unsigned> counter{0};
    ::mkdir(dir.c_str(), 0755);
    std::string tmp = path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++);
    int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0) throw std::runtime_error("cannot create " + tmp + ": " + std::strerror(errno));
    std::size_t done = 0;
    while (done < data.size()) {
        ssize_t n = ::write(fd, data.data() + done, data.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            std::string why = std::strerror(errno);
            ::close(fd);
            ::unlink(tmp.c_str());
            throw std::runtime_error("cannot write " + tmp + ": " + why);
        }
        done += static_cast<std::size_t>(n);
    }
    bool ok = ::fsync(fd) == 0;
    ok = ::close(fd) == 0 && ok;
    if (!ok || std::rename(tmp.c_str(), path.c_str()) != 0) {
        std::string why = std::strerror(errno);
        ::unlink(tmp.c_str());
        throw std::runtime_error("cannot store " + path + ": " + why);
    }
    int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        ::fsync(dfd);
        ::close(dfd);
    }
}

}  // namespace

// -- the client ---------------------------------------------------------------------------

struct Client::Impl {
    std::string url, token, cache_dir;
    Options options;
    CURL* curl = nullptr;
    std::map<std::string, Maps> kept;  // by cache key: the last verified maps of each request

    std::string escape(const std::string& s) {
        char* e = curl_easy_escape(curl, s.c_str(), static_cast<int>(s.size()));
        std::string out = e ? e : "";
        curl_free(e);
        return out;
    }

    Response request(const std::string& path, const std::vector<std::string>& headers,
                     const std::string* post = nullptr) {
        Response r;
        curl_easy_reset(curl);
        std::string full = url + path;
        curl_easy_setopt(curl, CURLOPT_URL, full.c_str());
        curl_easy_setopt(curl, CURLOPT_WRITEFUNCTION, on_body);
        curl_easy_setopt(curl, CURLOPT_WRITEDATA, &r);
        curl_easy_setopt(curl, CURLOPT_HEADERFUNCTION, on_header);
        curl_easy_setopt(curl, CURLOPT_HEADERDATA, &r);
        curl_easy_setopt(curl, CURLOPT_TIMEOUT_MS, options.timeout_ms);
        curl_easy_setopt(curl, CURLOPT_CONNECTTIMEOUT_MS, std::min(options.timeout_ms, 5000L));
        curl_easy_setopt(curl, CURLOPT_NOSIGNAL, 1L);
        curl_slist* list = nullptr;
        std::string auth = "Authorization: Bearer " + token;
        if (!token.empty()) list = curl_slist_append(list, auth.c_str());
        for (const auto& h : headers) list = curl_slist_append(list, h.c_str());
        if (post) {
            list = curl_slist_append(list, "Content-Type: application/json");
            curl_easy_setopt(curl, CURLOPT_POSTFIELDS, post->c_str());
            curl_easy_setopt(curl, CURLOPT_POSTFIELDSIZE, static_cast<long>(post->size()));
        }
        curl_easy_setopt(curl, CURLOPT_HTTPHEADER, list);
        CURLcode code = curl_easy_perform(curl);
        curl_slist_free_all(list);
        if (code != CURLE_OK)
            throw TransportError(std::string(curl_easy_strerror(code)) + " (" + full + ")");
        curl_easy_getinfo(curl, CURLINFO_RESPONSE_CODE, &r.status);
        return r;
    }

    std::string query(const MapsRequest& q) const {
        std::string s = std::string("format=bin&map_type=") + to_string(q.map_type) +
                        "&direction=" + q.direction;
        if (q.width) s += "&width=" + std::to_string(q.width);
        if (q.height) s += "&height=" + std::to_string(q.height);
        if (q.alpha) s += "&alpha=" + number(*q.alpha);
        if (q.version) s += "&version=" + std::to_string(*q.version);
        return s;
    }

    std::string path_of(const std::string& camera, const MapsRequest& q) const {
        if (cache_dir.empty()) return "";
        std::string safe;
        for (char c : camera.substr(0, 64)) safe += std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' ? c : '_';
        char hex[17];
        std::snprintf(hex, sizeof hex, "%016llx",
                      static_cast<unsigned long long>(fnv1a(url + "\n" + camera + "\n" + query(q))));
        return cache_dir + "/" + safe + "-" + hex + ".umaps";
    }

    void warn(const std::string& text) {
        if (options.on_warning) options.on_warning(text);
        else std::cerr << "undistort: warning: " << text << "\n";
    }

    // The verified cached maps of this entry, or none (a damaged file is ignored, and said so).
    std::optional<Maps> cached(const std::string& key, const std::string& path) {
        auto it = kept.find(key);
        if (it != kept.end()) return it->second;
        std::string body;
        if (path.empty() || !read_file(path, body)) return std::nullopt;
        try {
            Maps m = decode_maps(body);
            kept[key] = m;
            return m;
        } catch (const FormatError& e) {
            warn("ignoring the damaged cache entry " + path + " (" + e.what() + "); downloading the maps again");
            return std::nullopt;
        }
    }
};

Client::Client(std::string url, std::string token, std::string cache_dir, Options options)
    : impl_(new Impl) {
    static std::once_flag once;
    std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
    while (!url.empty() && url.back() == '/') url.pop_back();
    impl_->url = std::move(url);
    impl_->token = std::move(token);
    while (cache_dir.size() > 1 && cache_dir.back() == '/') cache_dir.pop_back();
    impl_->cache_dir = std::move(cache_dir);
    impl_->options = std::move(options);
    impl_->curl = curl_easy_init();
    if (!impl_->curl) {
        delete impl_;
        throw std::runtime_error("curl_easy_init failed");
    }
}

Client::~Client() {
    curl_easy_cleanup(impl_->curl);
    delete impl_;
}

std::string Client::cache_path(const std::string& camera, const MapsRequest& request) const {
    return impl_->path_of(camera, request);
}

Maps Client::maps(const std::string& camera, const MapsRequest& request) {
    Impl& d = *impl_;
    const std::string path = d.path_of(camera, request);
    const std::string key = camera + "\n" + d.query(request);
    std::optional<Maps> kept = d.cached(key, path);
    std::vector<std::string> headers = {std::string("Accept: ") + kMediaType};
    if (kept) headers.push_back("If-None-Match: " + kept->etag);

    auto offline = [&](const std::string& reason) -> Maps {
        if (kept && d.options.offline_fallback) {
            Maps m = *kept;
            struct stat st{};
            std::string when = !path.empty() && ::stat(path.c_str(), &st) == 0 ? ", stored " + utc(st.st_mtime) : "";
            m.source = Source::Offline;
            m.warning = "the service is unreachable (" + reason + "); using the cached maps of profile version " +
                        std::to_string(m.profile_version) + " (ETag " + m.etag + when + ")";
            d.warn(m.warning);
            return m;
        }
        std::string why = kept ? "the offline fallback is off"
                               : (d.cache_dir.empty() ? "no cache dir" : "no cached maps of this request in " + d.cache_dir);
        throw UnreachableError(0, "unreachable", reason + "; " + why);
    };

    Response r;
    try {
        r = d.request("/cameras/" + d.escape(camera) + "/maps?" + d.query(request), headers);
    } catch (const TransportError& e) {
        return offline(e.what());
    }
    if (r.status == 304 && kept) {
        Maps m = *kept;
        m.source = Source::Revalidated;
        return m;
    }
    if (r.status >= 500) return offline(error_of(r).what());
    if (r.status != 200) throw error_of(r);  // 401, 403, 404, 422: never answered from the cache
    Maps m;
    try {
        m = decode_maps(r.body);
    } catch (const FormatError& e) {
        return offline(std::string("the service sent damaged maps: ") + e.what());
    }
    auto tag = r.headers.find("etag");
    if (tag == r.headers.end() || tag->second != m.etag)
        return offline("the maps' ETag differs from the answer's");
    m.source = Source::Server;
    d.kept[key] = m;
    if (!path.empty()) {
        try {
            write_atomically(d.cache_dir, path, r.body);
        } catch (const std::runtime_error& e) {
            d.warn(std::string("the maps were not cached: ") + e.what());
        }
    }
    return m;
}

Points Client::points(const std::string& route, const std::string& units_field,
                      const std::string& camera, const std::vector<cv::Point2d>& pts,
                      const PointsRequest& q) {
    Impl& d = *impl_;
    std::string body = "{\"points\": [";
    for (std::size_t i = 0; i < pts.size(); ++i)
        body += (i ? ", [" : "[") + number(pts[i].x) + ", " + number(pts[i].y) + "]";
    body += "], \"" + units_field + "\": \"" + q.units + "\"}";
    std::string query;
    auto add = [&](const std::string& k, const std::string& v) { query += (query.empty() ? "?" : "&") + k + "=" + v; };
    if (q.alpha) add("alpha", number(*q.alpha));
    if (q.width) add("width", std::to_string(q.width));
    if (q.height) add("height", std::to_string(q.height));
    if (q.version) add("version", std::to_string(*q.version));
    Response r;
    try {
        r = d.request("/cameras/" + d.escape(camera) + "/" + route + query, {}, &body);
    } catch (const TransportError& e) {
        throw UnreachableError(0, "unreachable", e.what());
    }
    if (r.status != 200) throw error_of(r);
    Points out;
    try {
        Json doc = JsonReader(r.body).document();
        const Json* p = doc.get("points");
        const Json* v = doc.get("valid");
        if (!p || !v || p->items.size() != v->items.size()) throw std::runtime_error("no points or valid");
        for (const auto& item : p->items) {
            bool ok = item.items.size() == 2 && item.items[0].kind == Json::Number;
            out.points.emplace_back(ok ? item.items[0].num : NAN, ok ? item.items[1].num : NAN);
        }
        for (const auto& item : v->items) out.valid.push_back(item.b);
        const Json* P = doc.get("camera_matrix");
        if (P && P->kind == Json::Array && P->items.size() == 3)
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) out.camera_matrix(i, j) = P->items[i].items.at(j).num;
    } catch (const std::exception& e) {
        throw Error(0, "bad_response", std::string("the service's answer is not what ") + route + " sends: " + e.what());
    }
    return out;
}

Points Client::undistort_points(const std::string& camera, const std::vector<cv::Point2d>& pts,
                                const PointsRequest& request) {
    return points("undistort-points", "output", camera, pts, request);
}

Points Client::distort_points(const std::string& camera, const std::vector<cv::Point2d>& pts,
                              const PointsRequest& request) {
    return points("distort-points", "input", camera, pts, request);
}

}  // namespace undistort
