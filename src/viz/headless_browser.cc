#include "viz/headless_browser.h"

#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <regex>
#include <sstream>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic::viz {
namespace fs = std::filesystem;

std::optional<fs::path> find_chromium() {
  if (const char* env = std::getenv("EPISODIC_CHROMIUM"); env && *env) {
    if (fs::exists(env)) return fs::path(env);
  }
  const char* path = std::getenv("PATH");
  if (!path) return std::nullopt;
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    for (const char* name : {"chromium", "chromium-browser"}) {
      const fs::path p = fs::path(dir) / name;
      if (::access(p.c_str(), X_OK) == 0) return p;
    }
  }
  return std::nullopt;
}

namespace {
std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}
}  // namespace

PageCheck check_page_images(const fs::path& chromium, const fs::path& html, int timeout_s) {
  const fs::path page = fs::absolute(html);
  std::string text = read_file(page);
  static const char* kScript =
      "<script>window.addEventListener('load',function(){var im=document.images,n=0;"
      "for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)n++;}"
      "var d=document.createElement('div');d.id='episodic-image-check';"
      "d.textContent='images '+n+'/'+im.length;document.body.appendChild(d);});</script>";
  const size_t at = text.rfind("</body>");
  text.insert(at == std::string::npos ? text.size() : at, kScript);
  const fs::path copy = page.parent_path() /
                        (".check." + std::to_string(::getpid()) + "." + page.filename().string());
  const fs::path profile = fs::temp_directory_path() / ("episodic-chromium-" + std::to_string(::getpid()));
  write_file_atomic(copy, text);
  const std::string cmd = "timeout " + std::to_string(timeout_s) + " " + shell_quote(chromium.string()) +
                          " --headless --no-sandbox --disable-gpu --disable-background-networking"
                          " --disable-component-update --disable-sync --no-first-run --disable-dev-shm-usage"
                          " --allow-file-access-from-files --virtual-time-budget=5000 --user-data-dir=" +
                          shell_quote(profile.string()) + " --dump-dom " +
                          shell_quote("file://" + copy.string()) + " 2>/dev/null";
  PageCheck out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    fs::remove(copy);
    throw Error("cannot start '" + chromium.string() + "'");
  }
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.dom.append(buf.data(), n);
  ::pclose(p);
  std::error_code ec;
  fs::remove(copy, ec);
  fs::remove_all(profile, ec);
  std::smatch m;
  static const std::regex kCount("id=\"episodic-image-check\">images (\\d+)/(\\d+)<");
  if (std::regex_search(out.dom, m, kCount)) {
    out.rendered = true;
    out.images_loaded = std::stoi(m[1]);
    out.images_total = std::stoi(m[2]);
  }
  return out;
}

}  // namespace episodic::viz
