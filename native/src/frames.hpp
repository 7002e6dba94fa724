// The frames of a stream (docs/format.md "Decoding procedure": "Reconstructing a
// cluster", "Output", "Decoding a ghost stream"): the state a decoder keeps between
// calls (faces, motion, key-frames, one cluster's basis and transfer) and the frame
// decode behind smsh_decode_frames.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "internal.hpp"

namespace smsh {

class FrameDecoder {
  public:
    // `s`: the (inner, for a ghost stream) single-resolution stream, parsed and checked;
    // `g`: the ghost layer, or NULL. Both must outlive the decoder. Decodes what the
    // Python Decoder decodes when it is created (faces, key-frames, motion, isolated
    // vertices), so that a defect there has the Python's status.
    FrameDecoder(const Single &s, const Ghost *g);
    ~FrameDecoder();

    // Decode the clusters of one call on up to n threads (1: the caller's thread only).
    void set_threads(size_t n);

    // Frames first .. first + count - 1, world positions, into out (count x V x 3).
    template <class T>
    void decode(uint32_t first, uint32_t count, T *out);

    struct Impl;

  private:
    std::unique_ptr<Impl> p_;
};

}  // namespace smsh
