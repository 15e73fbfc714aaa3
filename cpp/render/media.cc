#include "cpp/render/media.h"

#include <unistd.h>

#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <stdexcept>

namespace hiroc::render {
namespace {

// "<dir>/.<name>.tmp<pid>.<ext>": the same extension, so OpenCV picks the same encoder.
std::string TempName(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  const std::string dir = slash == std::string::npos ? "" : path.substr(0, slash + 1);
  const std::string ext = dot == std::string::npos || (slash != std::string::npos && dot < slash)
                              ? ""
                              : path.substr(dot);
  const std::string base = path.substr(dir.size(), path.size() - dir.size() - ext.size());
  return dir + "." + base + ".tmp" + std::to_string(getpid()) + ext;
}

void Commit(const std::string& tmp, const std::string& path) {
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot move " + tmp + " to " + path);
  }
}

cv::Mat Bgr(const uint8_t* rgb, int height, int width) {
  cv::Mat in(height, width, CV_8UC3, const_cast<uint8_t*>(rgb));
  cv::Mat out;
  cv::cvtColor(in, out, cv::COLOR_RGB2BGR);
  return out;
}

}  // namespace

void WritePng(const std::string& path, const uint8_t* rgb, int height, int width) {
  if (height < 1 || width < 1) throw std::invalid_argument("WritePng: empty image");
  const std::string tmp = TempName(path);
  bool ok = false;
  try {
    ok = cv::imwrite(tmp, Bgr(rgb, height, width));
  } catch (const cv::Exception& e) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + ": " + e.what());
  }
  if (!ok) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write " + path + " (does its folder exist?)");
  }
  Commit(tmp, path);
}

struct VideoWriter::Impl {
  cv::VideoWriter writer;
};

VideoWriter::VideoWriter(const std::string& path, int height, int width, double fps)
    : impl_(std::make_unique<Impl>()), path_(path), tmp_(TempName(path)), height_(height),
      width_(width) {
  if (height < 8 || width < 8) throw std::invalid_argument("video frames must be at least 8x8");
  if (!(fps > 0)) throw std::invalid_argument("fps must be positive");
  impl_->writer.open(tmp_, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps,
                     cv::Size(width, height));
  if (!impl_->writer.isOpened()) {
    throw std::runtime_error("cannot open " + path + " for mp4 writing (OpenCV built without "
                             "FFmpeg, or the folder does not exist)");
  }
}

VideoWriter::~VideoWriter() {
  if (!impl_->writer.isOpened()) return;
  impl_->writer.release();
  std::remove(tmp_.c_str());
}

void VideoWriter::Write(const uint8_t* rgb, const std::string& caption) {
  if (!impl_->writer.isOpened()) throw std::runtime_error("the video is closed");
  cv::Mat frame = Bgr(rgb, height_, width_);
  if (!caption.empty()) {
    // white text on a dark band, sized to the frame
    const double scale = 0.32 * width_ / 128.0;
    const int thickness = std::max(1, width_ / 256);
    int baseline = 0;
    const cv::Size size = cv::getTextSize(caption, cv::FONT_HERSHEY_SIMPLEX, scale, thickness,
                                          &baseline);
    const int band = size.height + baseline + 4;
    cv::Mat roi = frame(cv::Rect(0, height_ - band, width_, band));
    roi *= 0.35;
    cv::putText(frame, caption, cv::Point(2, height_ - baseline - 2), cv::FONT_HERSHEY_SIMPLEX,
                scale, cv::Scalar(255, 255, 255), thickness, cv::LINE_AA);
  }
  impl_->writer.write(frame);
  ++frames_;
}

void VideoWriter::Close() {
  if (!impl_->writer.isOpened()) return;
  impl_->writer.release();
  Commit(tmp_, path_);
}

}  // namespace hiroc::render
