// process.hpp: start the project's real programs as child processes for the
// end-to-end tests, with stdout/stderr captured to files.
#pragma once
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <random>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace isostream::test {

struct Process {
  pid_t pid = -1;
  std::string out, err;  // capture files

  static Process start(const std::vector<std::string>& argv, const std::string& capture_base) {
    Process p;
    p.out = capture_base + ".out";
    p.err = capture_base + ".err";
    p.pid = fork();
    if (p.pid == 0) {
      const int o = ::open(p.out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = ::open(p.err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(o, 1);
      dup2(e, 2);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
    return p;
  }
  // Exit status, or -1 if it did not exit within the timeout (then killed).
  int wait(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    int status = 0;
    while (std::chrono::steady_clock::now() < until) {
      if (waitpid(pid, &status, WNOHANG) == pid) {
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    pid = -1;
    return -1;
  }
  void signal(int sig) const { if (pid > 0) kill(pid, sig); }
  ~Process() {
    if (pid > 0) { kill(pid, SIGKILL); int s; waitpid(pid, &s, 0); }
  }
  Process() = default;
  Process(Process&& o) noexcept : pid(o.pid), out(std::move(o.out)), err(std::move(o.err)) { o.pid = -1; }
  Process& operator=(Process&& o) noexcept {
    std::swap(pid, o.pid); out = std::move(o.out); err = std::move(o.err);
    return *this;
  }
  std::string read_out() const { return slurp(out); }
  std::string read_err() const { return slurp(err); }
  static std::string slurp(const std::string& path) {
    std::ifstream in(path);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
};

// A loopback TCP port free now, for a server a test starts. Not one the
// kernel hands out (bind to port 0): those come from the ephemeral range,
// where every outgoing connection on the machine also takes its source
// port, so another test's client could hold it by the time the server binds
// (a nats-server route port was lost that way). Instead a random port below
// that range that binds now.
inline int free_tcp_port() {
  int low = 32768;  // the start of the ephemeral range (Linux's default unless the file says otherwise)
  if (std::ifstream r("/proc/sys/net/ipv4/ip_local_port_range"); r) r >> low;
  const int lo = 10000, hi = std::max(lo + 1000, low);
  std::random_device random;
  for (int attempt = 0; attempt < 1000; ++attempt) {
    const int port = lo + int(random() % unsigned(hi - lo));
    const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(std::uint16_t(port));
    const bool free = bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    close(fd);
    if (free) return port;
  }
  return 0;  // nothing free below the ephemeral range: the caller's server fails to bind, loudly
}

inline std::string bin(const std::string& rel) { return std::string(ISOSTREAM_BINARY_DIR) + "/" + rel; }

// Value of "key":N in the JSON summary line a watcher prints.
inline long json_field(const std::string& json, const std::string& key) {
  const auto at = json.find("\"" + key + "\":");
  if (at == std::string::npos) return -1;
  return std::stol(json.substr(at + key.size() + 3));
}

}  // namespace isostream::test
