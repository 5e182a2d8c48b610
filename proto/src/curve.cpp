// curve.cpp: see curve.hpp.
#include "isostream/proto/curve.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>

namespace isostream::proto {

namespace {

bool valid_z85_key(const std::string& k) {
  if (k.size() != 40) return false;
  std::array<std::uint8_t, 32> raw{};
  return zmq_z85_decode(raw.data(), k.c_str()) != nullptr;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

// A ZPL value: "quoted", 'quoted', or a bare word up to a comment.
std::string zpl_value(std::string_view v) {
  v = trim(v);
  if (!v.empty() && (v.front() == '"' || v.front() == '\'')) {
    const auto end = v.find(v.front(), 1);
    return std::string(v.substr(1, end == std::string_view::npos ? std::string_view::npos : end - 1));
  }
  return std::string(trim(v.substr(0, v.find('#'))));
}

std::string read_small_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) throw CertificateError(path + ": " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw CertificateError(path + ": not a regular file");
  }
  std::string text(kMaxCertificateBytes + 1, '\0');
  std::size_t got = 0;
  while (got < text.size()) {
    const ssize_t n = ::read(fd, text.data() + got, text.size() - got);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    got += std::size_t(n);
  }
  ::close(fd);
  if (got > kMaxCertificateBytes)
    throw CertificateError(path + ": larger than " + std::to_string(kMaxCertificateBytes) + " bytes: not a certificate");
  text.resize(got);
  return text;
}

void write_file(const std::string& path, const std::string& text, mode_t mode) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) throw CertificateError(path + ": " + std::strerror(errno));
  // The mode exactly, whatever the umask: a secret file is 0600.
  bool ok = ::fchmod(fd, mode) == 0;
  std::size_t done = 0;
  while (ok && done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) done += std::size_t(n);
  }
  ok = ::fsync(fd) == 0 && ok;
  ok = ::close(fd) == 0 && ok;
  if (!ok) {
    const std::string why = std::strerror(errno);
    ::unlink(path.c_str());
    throw CertificateError(path + ": " + why);
  }
}

std::string certificate_text(const CurveKey& k, bool secret) {
  char when[64] = "";
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  ::gmtime_r(&now, &tm);
  std::strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S UTC", &tm);
  std::string t = "#   ****  Generated on " + std::string(when) + " by isostream keygen  ****\n";
  t += secret ? "#   ZeroMQ CURVE **Secret** Certificate\n"
                "#   DO NOT PROVIDE THIS FILE TO OTHER USERS nor change its permissions.\n"
              : "#   ZeroMQ CURVE Public Certificate\n"
                "#   Exchange securely, or use a secure mechanism to verify the contents\n"
                "#   of this file after exchange.\n";
  t += "\nmetadata\ncurve\n    public-key = \"" + k.public_key + "\"\n";
  if (secret) t += "    secret-key = \"" + k.secret_key + "\"\n";
  return t;
}

}  // namespace

bool valid_certificate_name(std::string_view name) {
  if (name.empty() || name.size() > 64 || name.front() == '.') return false;
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string certificate_name(const std::string& path) {
  std::string base = std::filesystem::path(path).filename().string();
  for (const char* ext : {".key_secret", ".key"}) {
    const std::size_t n = std::strlen(ext);
    if (base.size() > n && base.compare(base.size() - n, n, ext) == 0) return base.substr(0, base.size() - n);
  }
  return base;
}

CurveKey read_certificate(const std::string& path) {
  CurveKey k = parse_certificate(read_small_file(path), path);
  struct stat st {};
  k.secret_exposed = !k.secret_key.empty() && ::stat(path.c_str(), &st) == 0 && (st.st_mode & 077) != 0;
  return k;
}

CurveKey parse_certificate(std::string_view text, const std::string& path) {
  if (text.size() > kMaxCertificateBytes)
    throw CertificateError(path + ": larger than " + std::to_string(kMaxCertificateBytes) + " bytes: not a certificate");
  CurveKey k;
  std::string section;
  std::size_t start = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line(text.data() + start, end - start);
    start = end + 1;
    const std::string_view content = trim(line);
    if (content.empty() || content.front() == '#') continue;
    const bool indented = line.front() == ' ' || line.front() == '\t';
    if (!indented) {
      section = std::string(content);
      continue;
    }
    if (section != "curve") continue;
    const auto eq = content.find('=');
    if (eq == std::string_view::npos) continue;
    const std::string_view name = trim(content.substr(0, eq));
    if (name == "public-key") k.public_key = zpl_value(content.substr(eq + 1));
    if (name == "secret-key") k.secret_key = zpl_value(content.substr(eq + 1));
  }
  if (!valid_z85_key(k.public_key))
    throw CertificateError(path + ": no valid public-key (40 Z85 characters) in its curve section");
  if (!k.secret_key.empty()) {
    if (!valid_z85_key(k.secret_key)) throw CertificateError(path + ": the secret-key is not 40 Z85 characters");
    char derived[41] = {};
    if (zmq_curve_public(derived, k.secret_key.c_str()) != 0 || k.public_key != derived)
      throw CertificateError(path + ": the secret-key does not belong to the public-key");
  }
  return k;
}

CurveKey write_certificate_pair(const std::string& dir, const std::string& name) {
  if (!valid_certificate_name(name))
    throw CertificateError("key name '" + name + "': use 1-64 letters, digits, '.', '_' or '-', not starting with '.'");
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw CertificateError(dir + ": " + ec.message());
  const std::string pub = (std::filesystem::path(dir) / (name + ".key")).string();
  const std::string sec = pub + "_secret";
  for (const auto& p : {pub, sec})
    if (std::filesystem::exists(p, ec)) throw CertificateError(p + " exists: a key is never replaced (remove it first)");
  char pk[41] = {}, sk[41] = {};
  if (zmq_curve_keypair(pk, sk) != 0) throw CertificateError("libzmq has no CURVE support (built without libsodium)");
  CurveKey k{pk, sk, false};
  write_file(sec, certificate_text(k, true), 0600);
  try {
    write_file(pub, certificate_text(k, false), 0644);
  } catch (...) {
    ::unlink(sec.c_str());
    throw;
  }
  return k;
}

CurveClient load_curve_client(const std::string& server_file, const std::string& key_file) {
  if (server_file.empty() && key_file.empty()) return {};
  if (server_file.empty() || key_file.empty())
    throw CertificateError("CURVE needs both --curve-server (the daemon's public certificate) and --curve-key (yours)");
  CurveClient c;
  c.server_public = read_certificate(server_file).public_key;
  const CurveKey mine = read_certificate(key_file);
  if (mine.secret_key.empty())
    throw CertificateError(key_file + ": a public certificate; --curve-key needs the secret one (NAME.key_secret)");
  c.public_key = mine.public_key;
  c.secret_key = mine.secret_key;
  return c;
}

void apply_curve(zmq::socket_t& s, const CurveClient& c) {
  if (!c.enabled()) return;
  s.set(zmq::sockopt::curve_serverkey, c.server_public);
  s.set(zmq::sockopt::curve_publickey, c.public_key);
  s.set(zmq::sockopt::curve_secretkey, c.secret_key);
}

}  // namespace isostream::proto
