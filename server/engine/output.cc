#include "engine/output.h"

#include <stb_image_write.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <streambuf>
#include <utility>

#include "engine/error.h"
#include "engine/write_util.h"

namespace rad {
namespace {

using write_util::AppendBytes;
using write_util::PutShortest;

// A file written through stdio, so that a failure leaves its reason in errno: at the
// open, at a write, or at the close (where a full disk may first show). It is also an
// ostream's buffer, handing the file 64 KiB at a time, so that a large CSV is never held
// whole in memory.
class OutputFile : public std::streambuf {
  public:
    explicit OutputFile(const std::string& path)
        : path_(path), file_(std::fopen(path.c_str(), "wb")) {
        if (!file_) Fail(errno);
        setp(buffer_, buffer_ + sizeof(buffer_));
    }
    ~OutputFile() override {
        if (file_) std::fclose(file_);
    }
    OutputFile(const OutputFile&) = delete;
    OutputFile& operator=(const OutputFile&) = delete;

    // Writes what is buffered and closes the file; throws kInternal if any write failed.
    void Close() {
        Drain();
        const bool closed = std::fclose(std::exchange(file_, nullptr)) == 0;
        if (!closed && error_ == 0) error_ = errno;
        if (error_ != 0) Fail(error_);
    }

  private:
    int_type overflow(int_type c) override {
        if (!Drain()) return traits_type::eof();
        if (!traits_type::eq_int_type(c, traits_type::eof())) {
            *pptr() = traits_type::to_char_type(c);
            pbump(1);
        }
        return traits_type::not_eof(c);
    }
    // Hands the buffer to the file; false (and the reason kept) once a write has failed.
    bool Drain() {
        const size_t n = size_t(pptr() - pbase());
        if (error_ == 0 && std::fwrite(pbase(), 1, n, file_) != n) error_ = errno;
        setp(buffer_, buffer_ + sizeof(buffer_));
        return error_ == 0;
    }
    [[noreturn]] void Fail(int error) const {
        throw Error(ErrorCode::kInternal,
                    "cannot write " + path_ + ": " + std::strerror(error));
    }

    std::string path_;
    std::FILE* file_;
    int error_ = 0;
    char buffer_[1 << 16];
};

}  // namespace

float Exposure(const Scene& scene, const std::vector<PatchResult>& results) {
    double lum = 0, area = 0;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        if (!scene.emission(i).IsZero()) continue;
        const RgbD& b = results[i].radiosity;
        lum += scene.area(i) * (0.2126 * b[0] + 0.7152 * b[1] + 0.0722 * b[2]);
        area += scene.area(i);
    }
    return lum > 0 ? float(0.25 * area / lum) : 1.0f;
}

unsigned char ToSrgb8(float v) {
    v = std::clamp(v, 0.0f, 1.0f);
    v = v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1 / 2.4f) - 0.055f;
    return (unsigned char)std::lround(255 * v);
}

void WriteCsv(std::ostream& out, const Scene& scene,
              const std::vector<PatchResult>& results) {
    out << "patch,face,area,B_r,B_g,B_b,var_r,var_g,var_b\n";
    for (size_t i = 0; i < results.size(); ++i) {
        out << i << ',' << scene.patch(i).face << ',';
        PutShortest(out, scene.area(i));
        for (int c = 0; c < 3; ++c) out << ',', PutShortest(out, results[i].radiosity[c]);
        for (int c = 0; c < 3; ++c) out << ',', PutShortest(out, results[i].variance[c]);
        out << '\n';
    }
}

void WriteFileBytes(const std::string& path, std::string_view bytes) {
    OutputFile file(path);
    file.sputn(bytes.data(), std::streamsize(bytes.size()));
    file.Close();
}

void WriteCsvFile(const std::string& path, const Scene& scene,
                  const std::vector<PatchResult>& results) {
    OutputFile file(path);
    std::ostream out(&file);
    WriteCsv(out, scene, results);
    file.Close();
}

std::vector<RgbD> ReadReflectedCsv(const std::string& path, const Scene& scene) {
    const std::vector<PatchResult> results = ReadCsvFile(path, scene);
    std::vector<RgbD> b(results.size());
    for (size_t i = 0; i < b.size(); ++i)
        b[i] = results[i].radiosity - RgbD(scene.emission(i));
    return b;
}

std::vector<PatchResult> ReadCsvFile(const std::string& path, const Scene& scene) {
    std::ifstream in(path);
    if (!in) throw Error(ErrorCode::kNotFound, "result file " + path + ": cannot open");
    return ReadCsv(in, path, scene);
}

std::vector<PatchResult> ReadCsv(std::istream& in, const std::string& path, const Scene& scene) {
    std::string line;
    if (!std::getline(in, line) || line.rfind("patch,face,area,B_r,B_g,B_b", 0) != 0) {
        ThrowInvalid("result file " + path + ":1: not a radiosity CSV (header " +
                     "patch,face,area,B_r,B_g,B_b,... expected)");
    }
    std::vector<PatchResult> out;
    for (int number = 2; std::getline(in, line); ++number) {
        if (line.empty()) continue;
        double v[9];
        const char* p = line.data();
        const char* end = line.data() + line.size();
        for (int k = 0; k < 9; ++k) {
            auto [next, ec] = std::from_chars(p, end, v[k]);
            if (ec != std::errc() || (k < 8 && (next == end || *next != ','))) {
                ThrowInvalid("result file " + path + ":" + std::to_string(number) +
                             ": expected 9 comma-separated numbers");
            }
            if (!std::isfinite(v[k])) {
                ThrowInvalid("result file " + path + ":" + std::to_string(number) +
                             ": column " + std::to_string(k + 1) + " is not a finite number");
            }
            p = next + (k < 8 ? 1 : 0);
        }
        // Compared as doubles: a fuzzed index of -1 or 1e300 has no size_t value.
        if (v[0] != double(out.size())) {
            ThrowInvalid("result file " + path + ":" + std::to_string(number) +
                         ": patches must be listed in order");
        }
        out.push_back({RgbD(v[3], v[4], v[5]), RgbD(v[6], v[7], v[8])});
    }
    if (out.size() != scene.num_patches()) {
        ThrowInvalid("result file " + path + " has " + std::to_string(out.size()) +
                     " patches; the scene has " + std::to_string(scene.num_patches()));
    }
    return out;
}

Camera DefaultCamera(const Scene& scene) {
    Vec3 lo = scene.bounds_min(), hi = scene.bounds_max();
    Vec3 center = (lo + hi) * 0.5f;
    Vec3 ext = hi - lo;
    float fov = 40;
    float half = 0.5f * std::max(ext.x, ext.y) * 1.1f;
    float dist = half / std::tan(fov * 0.5f * float(M_PI) / 180) + 0.5f * ext.z;
    return {center + Vec3(0, 0, dist), center, Vec3(0, 1, 0), fov};
}

namespace {

// The picture's pixels: calls put(x, y, c) with c the mean of the pixel's samples of
// `shade` times `scale`; RenderShaded and RenderLinear differ only in what they keep.
template <typename Put>
void RenderPixels(const Scene& scene, const RayCaster& caster, float scale,
                  const Shader& shade, const RenderOptions& options, Put put) {
    const Camera cam = scene.camera().value_or(DefaultCamera(scene));
    const Vec3 forward = Normalize(cam.look_at - cam.eye);
    const Vec3 right = Normalize(Cross(forward, cam.up));
    const Vec3 up = Cross(right, forward);
    const float tan_half = std::tan(cam.vertical_fov_degrees * 0.5f * float(M_PI) / 180);
    const float aspect = float(options.width) / float(options.height);

    const int spa = std::max(1, options.samples_per_axis);
    tbb::parallel_for(0, options.height, [&](int y) {
        for (int x = 0; x < options.width; ++x) {
            Rgb sum;
            for (int sy = 0; sy < spa; ++sy) {
                for (int sx = 0; sx < spa; ++sx) {
                    float px = (x + (sx + 0.5f) / spa) / options.width * 2 - 1;
                    float py = 1 - (y + (sy + 0.5f) / spa) / options.height * 2;
                    Ray ray{cam.eye, forward + right * (px * tan_half * aspect) +
                                         up * (py * tan_half)};
                    // Skip back faces: step past them and look again.
                    for (int k = 0; k < 16; ++k) {
                        Hit hit = caster.Intersect(ray);
                        if (hit.miss()) break;
                        const Triangle& t = scene.triangles()[hit.triangle];
                        const Vec3 at = ray.origin + ray.direction * hit.t;
                        if (Dot(ray.direction, t.normal) < 0) {
                            sum += Rgb(shade(scene.triangle_patch(hit.triangle), at));
                            break;
                        }
                        ray.origin = at + Normalize(ray.direction) * scene.ray_offset();
                    }
                }
            }
            put(x, y, sum * (scale / float(spa * spa)));
        }
    });
}

}  // namespace

std::vector<unsigned char> RenderShaded(const Scene& scene, const RayCaster& caster,
                                        float exposure, const Shader& shade,
                                        const RenderOptions& options) {
    std::vector<unsigned char> image(size_t(options.width) * options.height * 3);
    RenderPixels(scene, caster, exposure, shade, options, [&](int x, int y, const Rgb& c) {
        unsigned char* p = &image[(size_t(y) * options.width + x) * 3];
        for (int k = 0; k < 3; ++k) p[k] = ToSrgb8(c[k]);
    });
    return image;
}

std::vector<float> RenderLinear(const Scene& scene, const RayCaster& caster, float scale,
                                const Shader& shade, const RenderOptions& options) {
    std::vector<float> image(size_t(options.width) * options.height * 3);
    RenderPixels(scene, caster, scale, shade, options, [&](int x, int y, const Rgb& c) {
        float* p = &image[(size_t(y) * options.width + x) * 3];
        for (int k = 0; k < 3; ++k) p[k] = c[k];
    });
    return image;
}

std::vector<unsigned char> RenderRgb8(const Scene& scene, const RayCaster& caster,
                                      const std::vector<PatchResult>& results,
                                      const RenderOptions& options) {
    return RenderShaded(
        scene, caster, Exposure(scene, results),
        [&](uint32_t patch, const Vec3&) { return results[patch].radiosity; }, options);
}

std::string PngBytes(const std::vector<unsigned char>& image, const RenderOptions& options) {
    std::string png;
    auto sink = [](void* context, void* data, int size) {
        auto* out = static_cast<std::string*>(context);
        out->append(static_cast<const char*>(data), size_t(size));
    };
    if (!stbi_write_png_to_func(sink, &png, options.width, options.height, 3,
                                image.data(), options.width * 3)) {
        throw Error(ErrorCode::kInternal, "PNG encoding failed");
    }
    return png;
}

void WritePng(const std::string& path, const Scene& scene, const RayCaster& caster,
              const std::vector<PatchResult>& results, const RenderOptions& options) {
    WriteFileBytes(path, PngBytes(RenderRgb8(scene, caster, results, options), options));
}

std::string PlyBytes(const Scene& scene, const std::vector<PatchResult>& results,
                     const std::string& comment) {
    static_assert(std::endian::native == std::endian::little,
                  "the PLY writer copies little-endian values as they are in memory");
    const float exposure = Exposure(scene, results);
    size_t vertices = 0;
    uint32_t widest = 0;
    for (const Patch& p : scene.patches()) {
        vertices += p.vertex_count;
        widest = std::max(widest, p.vertex_count);
    }
    const bool short_lists = widest <= 255;
    std::ostringstream header;
    header << "ply\nformat binary_little_endian 1.0\n";
    if (!comment.empty()) header << "comment " << comment << "\n";
    header << "comment vertex colours: patch radiosity B, exposure " << exposure
           << ", sRGB\n"
           << "element vertex " << vertices << "\n"
           << "property float x\nproperty float y\nproperty float z\n"
           << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
           << "property float B_r\nproperty float B_g\nproperty float B_b\n"
           << "element face " << scene.num_patches() << "\n"
           << "property list " << (short_lists ? "uchar" : "uint")
           << " uint vertex_indices\n"
           << "property float B_r\nproperty float B_g\nproperty float B_b\n"
           << "end_header\n";
    std::string out = std::move(header).str();
    out.reserve(out.size() + vertices * 27 + scene.num_patches() * (1 + 4 * 4 + 12));
    const std::vector<Vec3>& v = scene.vertices();
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const Patch& p = scene.patch(i);
        unsigned char rgb[3];
        for (int c = 0; c < 3; ++c)
            rgb[c] = ToSrgb8(float(results[i].radiosity[c]) * exposure);
        for (uint32_t k = 0; k < p.vertex_count; ++k) {
            const Vec3& x = v[p.first_vertex + k];
            AppendBytes(&out, x.x);
            AppendBytes(&out, x.y);
            AppendBytes(&out, x.z);
            out.append(reinterpret_cast<const char*>(rgb), 3);
            for (int c = 0; c < 3; ++c) AppendBytes(&out, float(results[i].radiosity[c]));
        }
    }
    uint32_t next = 0;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const Patch& p = scene.patch(i);
        if (short_lists) {
            AppendBytes(&out, uint8_t(p.vertex_count));
        } else {
            AppendBytes(&out, p.vertex_count);
        }
        for (uint32_t k = 0; k < p.vertex_count; ++k) AppendBytes(&out, next++);
        for (int c = 0; c < 3; ++c) AppendBytes(&out, float(results[i].radiosity[c]));
    }
    return out;
}

void WritePlyFile(const std::string& path, const Scene& scene,
                  const std::vector<PatchResult>& results, const std::string& comment) {
    const std::string bytes = PlyBytes(scene, results, comment);
    std::ofstream out(path, std::ios::binary);
    if (!out) ThrowInvalid("cannot write " + path);
    out.write(bytes.data(), std::streamsize(bytes.size()));
    if (!out.flush()) ThrowInvalid("cannot write " + path);
}

}  // namespace rad
