// Writing what the renderer makes: PNG stills (contact sheets) and mp4 rollout videos with a
// caption (the current subgoal) drawn on each frame, through OpenCV. Files appear complete or
// not at all: they are written under a temporary name and renamed.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

namespace hiroc::render {

// rgb: (height, width, 3) uint8. Throws std::runtime_error when the file cannot be written.
void WritePng(const std::string& path, const uint8_t* rgb, int height, int width);

class VideoWriter {
 public:
  // mp4 (MPEG-4 part 2, "mp4v"), frames of (height, width, 3) uint8 RGB at `fps`.
  VideoWriter(const std::string& path, int height, int width, double fps);
  ~VideoWriter();  // an unclosed video is discarded
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  // `caption` is drawn in a band along the bottom (empty: none).
  void Write(const uint8_t* rgb, const std::string& caption);
  void Close();  // finishes the file and moves it into place
  int frames() const { return frames_; }
  int height() const { return height_; }
  int width() const { return width_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, tmp_;
  int height_, width_, frames_ = 0;
};

}  // namespace hiroc::render
