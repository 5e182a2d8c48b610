# Alerting rules for isostreamd (checked by `promtool check rules` in
# tests/monitoring_test.sh). Thresholds are starting points: tune them to
# the array's frame rate and the latency its operators need.
groups:
  - name: isostream
    rules:
      - alert: IsostreamDaemonDown
        expr: up{job="isostreamd"} == 0
        for: 1m
        labels: {severity: critical}
        annotations:
          summary: "isostreamd {{ $labels.instance }} is not answering /metrics"

      - alert: IsostreamNotReady
        # Not ready: starting, or the state store is failing (frames are not acknowledged).
        expr: isostream_ready == 0 or isostream_store_ok == 0
        for: 2m
        labels: {severity: critical}
        annotations:
          summary: "isostreamd {{ $labels.instance }} is not ready (store failing or still starting)"

      - alert: IsostreamFramesRejected
        expr: sum by (instance) (rate(isostream_frames_rejected_total[5m])) > 1
        for: 5m
        labels: {severity: warning}
        annotations:
          summary: "isostreamd {{ $labels.instance }} rejects {{ $value | humanize }} frames/s"
          description: "See isostream_frames_rejected_total by reason; docs/PROTOCOL.md lists what each means."

      - alert: IsostreamLostFrames
        expr: increase(isostream_lost_frames_total[10m]) > 0
        for: 0m
        labels: {severity: warning}
        annotations:
          summary: "gateways' frame_seq jumped: {{ $value | humanize }} frames lost in 10 min on {{ $labels.instance }}"

      - alert: IsostreamRemeshLatencyHigh
        expr: histogram_quantile(0.99, sum by (instance, le) (rate(isostream_remesh_seconds_bucket[5m]))) > 0.25
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "p99 remesh time {{ $value | humanizeDuration }} on {{ $labels.instance }}"

  # Cluster mode: every shard daemon (isostreamd --bus) also exposes these.
  - name: isostream-cluster
    rules:
      - alert: IsostreamShardBusDown
        expr: isostream_bus_connected == 0
        for: 1m
        labels: {severity: critical}
        annotations:
          summary: "shard {{ $labels.instance }} has no bus connection (/readyz fails; frames wait in JetStream)"

      - alert: IsostreamShardLagging
        # Pieces in the shard's stream not yet committed: the shard cannot keep up.
        expr: isostream_bus_consumer_lag > 20000
        for: 5m
        labels: {severity: warning}
        annotations:
          summary: "shard {{ $labels.instance }} is {{ $value | humanize }} pieces behind its stream"

      - alert: IsostreamShardTakenOver
        expr: increase(isostream_lease_takeovers_total[10m]) > 0
        for: 0m
        labels: {severity: warning}
        annotations:
          summary: "{{ $labels.instance }} took over a shard's lease: its previous owner was lost"

      - alert: IsostreamShardRedeliveries
        # Messages delivered again: acks are being lost or the shard restarts.
        expr: rate(isostream_bus_redeliveries_total[5m]) > 1
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "shard {{ $labels.instance }} sees {{ $value | humanize }} redeliveries/s"
