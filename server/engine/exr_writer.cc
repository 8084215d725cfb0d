#include "engine/exr_writer.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>

#include <cstddef>
#include <cstring>
#include <exception>
#include <stdexcept>

#include "engine/error.h"

namespace rad {
namespace {

// OpenEXR's output stream into a string (it seeks back to write its line offsets).
class StringOStream : public Imf::OStream {
  public:
    StringOStream() : Imf::OStream("memory") {}
    void write(const char c[], int n) override {
        const size_t end = pos_ + size_t(n);
        if (end > bytes_.size()) bytes_.resize(end);
        std::memcpy(bytes_.data() + pos_, c, size_t(n));
        pos_ = end;
    }
    uint64_t tellp() override { return pos_; }
    void seekp(uint64_t pos) override { pos_ = size_t(pos); }
    std::string& bytes() { return bytes_; }

  private:
    std::string bytes_;
    size_t pos_ = 0;
};

class StringIStream : public Imf::IStream {
  public:
    explicit StringIStream(std::string_view bytes) : Imf::IStream("memory"), bytes_(bytes) {}
    bool read(char c[], int n) override {
        if (pos_ > bytes_.size() || size_t(n) > bytes_.size() - pos_) {
            throw std::runtime_error("unexpected end of file");
        }
        std::memcpy(c, bytes_.data() + pos_, size_t(n));
        pos_ += size_t(n);
        return pos_ < bytes_.size();
    }
    uint64_t tellg() override { return pos_; }
    void seekg(uint64_t pos) override { pos_ = size_t(pos); }

  private:
    std::string_view bytes_;
    size_t pos_ = 0;
};

}  // namespace

std::string ExrBytes(const std::vector<float>& rgb, int width, int height) {
    if (width < 1 || height < 1 || rgb.size() != size_t(width) * size_t(height) * 3) {
        throw Error(ErrorCode::kInternal, "EXR encoding: image size does not match");
    }
    try {
        Imf::Header header(width, height);
        header.compression() = Imf::ZIP_COMPRESSION;
        const char* names[3] = {"R", "G", "B"};
        Imf::FrameBuffer frame;
        for (int c = 0; c < 3; ++c) {
            header.channels().insert(names[c], Imf::Channel(Imf::FLOAT));
            // OpenEXR reads through a non-const pointer; it does not write the image.
            char* base = reinterpret_cast<char*>(const_cast<float*>(rgb.data() + c));
            frame.insert(names[c], Imf::Slice(Imf::FLOAT, base, 3 * sizeof(float),
                                              3 * sizeof(float) * size_t(width)));
        }
        StringOStream out;
        {
            Imf::OutputFile file(out, header);
            file.setFrameBuffer(frame);
            file.writePixels(height);
        }
        return std::move(out.bytes());
    } catch (const std::exception& e) {
        throw Error(ErrorCode::kInternal, std::string("EXR encoding failed: ") + e.what());
    }
}

ExrImage ReadExr(std::string_view bytes) {
    try {
        StringIStream in(bytes);
        Imf::InputFile file(in);
        const Imath::Box2i window = file.header().dataWindow();
        ExrImage image;
        image.width = window.max.x - window.min.x + 1;
        image.height = window.max.y - window.min.y + 1;
        for (const char* name : {"R", "G", "B"}) {
            if (!file.header().channels().findChannel(name)) {
                ThrowInvalid(std::string("EXR has no channel ") + name);
            }
        }
        image.rgb.assign(size_t(image.width) * size_t(image.height) * 3, 0.0f);
        Imf::FrameBuffer frame;
        const char* names[3] = {"R", "G", "B"};
        const size_t row = 3 * sizeof(float) * size_t(image.width);
        // OpenEXR addresses a slice by pixel coordinates, the data window's origin
        // included.
        char* origin = reinterpret_cast<char*>(image.rgb.data()) -
                       ptrdiff_t(window.min.x) * ptrdiff_t(3 * sizeof(float)) -
                       ptrdiff_t(window.min.y) * ptrdiff_t(row);
        for (int c = 0; c < 3; ++c) {
            frame.insert(names[c], Imf::Slice(Imf::FLOAT, origin + c * sizeof(float),
                                              3 * sizeof(float), row));
        }
        file.setFrameBuffer(frame);
        file.readPixels(window.min.y, window.max.y);
        return image;
    } catch (const Error&) {
        throw;
    } catch (const std::exception& e) {
        ThrowInvalid(std::string("not a readable EXR file: ") + e.what());
    }
}

std::string SolutionExrBytes(const Scene& scene, const RayCaster& caster,
                             const std::vector<PatchResult>& results,
                             const RenderOptions& options) {
    const Shader shade = [&](uint32_t patch, const Vec3&) { return results[patch].radiosity; };
    return ExrBytes(RenderLinear(scene, caster, 1.0f, shade, options), options.width,
                    options.height);
}

std::string ElementExrBytes(const RayCaster& caster, const ElementMesh& mesh,
                            const std::vector<PatchResult>& results, bool flat,
                            const RenderOptions& options) {
    const SmoothField field = mesh.Smooth(results);
    const Shader shade = [&](uint32_t patch, const Vec3& x) {
        if (flat) return results[mesh.Locate(patch, x).leaf].radiosity;
        return mesh.Evaluate(field, patch, x);
    };
    return ExrBytes(RenderLinear(mesh.scene(), caster, 1.0f, shade, options), options.width,
                    options.height);
}

}  // namespace rad
