// episodic/util/psnr.h — the project's one definition of PSNR.
//
// Usage:
//   double db = episodic::psnr(output, truth, n);              // floats, peak 1
//   double db8 = episodic::psnr_u8(output8, truth8, n);        // bytes, peak 255
//   double v = std::min(episodic::kPsnrCap, episodic::psnr_from_mse(mse));
//
// PSNR = 10·log10(peak² / MSE) over the whole frame, all channels, with the
// output clipped to [0, peak] first (docs/evaluation.md, "PSNR"). Clipping is
// what makes the definition right for every output activation: a sigmoid
// decoder never leaves [0, 1], but a relu decoder (output_activation "relu")
// can overshoot 1, and such a value is shown and saved as full intensity
// (tensor_to_clip clamps), so the error a viewer sees is that of the clipped
// value; scoring the raw overshoot would punish the model for light it can
// never display. Training validation, `eval psnr` and `reconstruct` /
// `predict` all use this. A perfect frame (MSE = 0) has infinite PSNR;
// summaries cap it at kPsnrCap dB so that means stay finite, and say so.
// Computed in double; pure functions, thread-safe.
#pragma once

#include <cstddef>
#include <cstdint>

namespace episodic {

/// PSNR values above this are reported as this (perfect reconstructions).
constexpr double kPsnrCap = 100.0;

/// 10·log10(peak² / mse); +inf for mse == 0. Precondition: mse >= 0, peak > 0.
double psnr_from_mse(double mse, double peak = 1.0);

/// output, truth: n floats; output is clipped to [0, peak] first.
double psnr(const float* output, const float* truth, size_t n, double peak = 1.0);

/// Same on 0..255 bytes (peak 255), computed in double (no wrap-around).
double psnr_u8(const uint8_t* output, const uint8_t* truth, size_t n);

}  // namespace episodic
