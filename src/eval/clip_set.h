// episodic/eval/clip_set.h — the labelled clips an evaluation reads, one at a time.
//
// Usage:
//   episodic::eval::InMemoryClipSet set({"push", "pull"});
//   set.add("clip-0", 0, clip);
//   for (size_t i = 0; i < set.size(); ++i) { Clip c = set.read(i); int y = set.label(i); }
//
// An evaluation streams clips through read() (a clip cache or decoded
// videos behind it), so a large split never has to sit in memory at once.
// Labels are indices into classes(), >= 0. Thread-safety: read() may be
// called from several threads (implementations must allow it).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "video/clip.h"

namespace episodic::eval {

class ClipSet {
 public:
  virtual ~ClipSet() = default;
  virtual size_t size() const = 0;
  /// Clip i: [T, H, W, 3] uint8 RGB.
  virtual Clip read(size_t i) const = 0;
  virtual int label(size_t i) const = 0;
  virtual const std::string& id(size_t i) const = 0;
  virtual const std::vector<std::string>& classes() const = 0;

  /// All labels, in order.
  std::vector<int> labels() const;
};

/// Clips held in memory (tests, small sets).
class InMemoryClipSet : public ClipSet {
 public:
  explicit InMemoryClipSet(std::vector<std::string> classes) : classes_(std::move(classes)) {}
  /// Throws episodic::Error for a label outside classes().
  void add(std::string id, int label, Clip clip);

  size_t size() const override { return clips_.size(); }
  Clip read(size_t i) const override { return clips_.at(i); }
  int label(size_t i) const override { return labels_.at(i); }
  const std::string& id(size_t i) const override { return ids_.at(i); }
  const std::vector<std::string>& classes() const override { return classes_; }

 private:
  std::vector<std::string> classes_, ids_;
  std::vector<int> labels_;
  std::vector<Clip> clips_;
};

/// The clips `indices` of another set (which must outlive the view).
class ClipSubset : public ClipSet {
 public:
  ClipSubset(const ClipSet& parent, std::vector<size_t> indices);
  size_t size() const override { return indices_.size(); }
  Clip read(size_t i) const override { return parent_.read(indices_.at(i)); }
  int label(size_t i) const override { return parent_.label(indices_.at(i)); }
  const std::string& id(size_t i) const override { return parent_.id(indices_.at(i)); }
  const std::vector<std::string>& classes() const override { return parent_.classes(); }

 private:
  const ClipSet& parent_;
  std::vector<size_t> indices_;
};

/// The indices of `frames` frames equally spaced over [0, available − 1]
/// (rounded; all of them when frames >= available).
std::vector<int> equidistant_frames(int available, int frames);

}  // namespace episodic::eval
