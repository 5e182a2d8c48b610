// snapshot_service.cpp: see snapshot_service.hpp.
#include "isostream/server/snapshot_service.hpp"

#include <algorithm>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::server {

using proto::Kind;

SnapshotService::SnapshotService(SnapshotLimits limits, Metrics& metrics, std::shared_ptr<spdlog::logger> log)
    : lim_(limits), metrics_(metrics), log_(std::move(log)) {}

std::optional<SnapshotService::Refusal> SnapshotService::open(const std::string& peer, const std::string& prefix,
                                                              const BrickCache& cache, std::uint64_t epoch,
                                                              std::uint64_t seq, Clock::time_point now) {
  if (const auto s = stalled_.find(peer); s != stalled_.end()) {
    if (now < s->second) {
      ++metrics_.snapshots_busy;
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(s->second - now).count();
      return Refusal{"busy: your last snapshot stalled", int(std::max<long long>(200, left))};
    }
    stalled_.erase(s);
  }
  auto mine = std::find_if(jobs_.begin(), jobs_.end(), [&](const Job& j) { return j.peer == peer; });
  if (mine == jobs_.end() && jobs_.size() >= lim_.max_snapshots) {
    ++metrics_.snapshots_busy;
    return Refusal{"busy: " + std::to_string(jobs_.size()) + " snapshots in progress", 200};
  }
  Job job;
  job.peer = peer;
  job.progress = now;
  job.seq = seq;
  job.epoch = epoch;
  job.bricks = cache.snapshot(prefix);
  log_->debug("snapshot requested bricks={} seq={}", job.bricks.size(), job.seq);
  if (mine != jobs_.end()) {
    // Asked again: its own snapshot starts over, but asking is not taking,
    // so the stall clock keeps running.
    job.progress = mine->progress;
    *mine = std::move(job);
  } else {
    jobs_.push_back(std::move(job));
  }
  return std::nullopt;
}

SnapshotService::Pump SnapshotService::pump_one(DaemonTransport& t, Job& j, const std::function<std::string()>& grid_info) {
  // Up to a chunk of messages, never blocking: a full queue leaves the rest
  // for a later pass (the other snapshots go on meanwhile).
  std::size_t budget = lim_.chunk;
  auto send = [&](std::string_view topic, std::string_view header, std::string_view payload) {
    const ReplyResult r = t.reply(j.peer, topic, header, payload);
    if (r == ReplyResult::Sent) {
      j.progress = Clock::now();
      --budget;
    }
    return r;
  };
  auto stopped = [](ReplyResult r) { return r == ReplyResult::Gone ? Pump::Gone : Pump::Blocked; };
  if (!j.info_sent) {
    const auto r = send(proto::kInfoTopic, proto::encode_header(proto::make_header(Kind::GridInfo, j.epoch, j.seq)),
                        grid_info());
    if (r != ReplyResult::Sent) return stopped(r);
    j.info_sent = true;
  }
  const std::string header = proto::encode_header(proto::make_header(Kind::Brick, j.epoch, 0));
  while (j.next < j.bricks.size()) {
    if (budget == 0) return Pump::Blocked;
    const auto& b = j.bricks[j.next];
    const auto r = send(b.topic, header, *b.payload);
    if (r != ReplyResult::Sent) return stopped(r);
    ++j.next;
  }
  const proto::SnapshotEnd end{j.seq, j.epoch, std::uint32_t(j.bricks.size())};
  const auto r = send(proto::kSnapshotEndTopic,
                      proto::encode_header(proto::make_header(Kind::SnapshotEnd, j.epoch, j.seq)),
                      proto::encode_snapshot_end(end));
  return r == ReplyResult::Sent ? Pump::Done : stopped(r);
}

bool SnapshotService::pump(DaemonTransport& t, const std::function<std::string()>& grid_info) {
  const auto now = Clock::now();
  bool progress = false;
  for (auto it = jobs_.begin(); it != jobs_.end();) {
    const std::size_t before = it->next;
    const bool had_info = it->info_sent;
    const Pump p = pump_one(t, *it, grid_info);
    progress |= it->next != before || it->info_sent != had_info || p == Pump::Done;
    if (p == Pump::Blocked && now - it->progress < std::chrono::milliseconds(lim_.stall_ms)) {
      ++it;
      continue;
    }
    if (p == Pump::Done) {
      ++metrics_.snapshots_served;
      log_->debug("snapshot served bricks={} seq={}", it->bricks.size(), it->seq);
    } else {
      ++metrics_.snapshots_dropped;
      if (p == Pump::Blocked) remember_stalled(it->peer, now);
      rate_log_.warn(*log_, "snapshot-dropped",
                     p == Pump::Gone ? "snapshot dropped: the client went away"
                                     : "snapshot dropped: the client took nothing for " +
                                           std::to_string(lim_.stall_ms) + " ms");
    }
    it = jobs_.erase(it);
  }
  return progress;
}

void SnapshotService::remember_stalled(const std::string& peer, Clock::time_point now) {
  if (stalled_.size() >= lim_.max_stalled_peers) {
    std::erase_if(stalled_, [&](const auto& e) { return e.second <= now; });
    if (stalled_.size() >= lim_.max_stalled_peers)  // all still refused: forget the one due first
      stalled_.erase(std::min_element(stalled_.begin(), stalled_.end(),
                                      [](const auto& a, const auto& b) { return a.second < b.second; }));
  }
  stalled_[peer] = now + std::chrono::milliseconds(lim_.penalty_ms);
}

}  // namespace isostream::server
