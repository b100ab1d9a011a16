// episodic/viz/headless_browser.h — checks that an HTML page renders, in headless Chromium.
//
// Usage (tests):
//   auto browser = episodic::viz::find_chromium();       // std::nullopt when absent
//   episodic::viz::PageCheck c = episodic::viz::check_page_images(*browser, "out/index.html");
//   EXPECT_EQ(c.images_loaded, c.images_total);
//
// check_page_images writes a copy of the page next to it with a small inline
// script that counts images that are complete with naturalWidth > 0, loads
// the copy with `chromium --headless --dump-dom` and reads the count back
// from the dumped DOM. The copy is removed afterwards; the page itself is
// never changed. Runs one browser process; takes about a second.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace episodic::viz {

/// The Chromium binary: $EPISODIC_CHROMIUM, else `chromium` or
/// `chromium-browser` on PATH. nullopt when none is found.
std::optional<std::filesystem::path> find_chromium();

struct PageCheck {
  bool rendered = false;  ///< the browser produced the DOM with the counter
  int images_total = 0;   ///< <img> elements on the page
  int images_loaded = 0;  ///< of those, complete with naturalWidth > 0
  std::string dom;        ///< the dumped DOM (for diagnostics)
};

/// Loads `html` in headless Chromium and counts loaded images. Throws
/// episodic::Error when the browser cannot be started.
PageCheck check_page_images(const std::filesystem::path& chromium, const std::filesystem::path& html,
                            int timeout_s = 60);

}  // namespace episodic::viz
