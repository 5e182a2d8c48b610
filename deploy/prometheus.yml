# Prometheus scrape configuration for isostream (compose's `prometheus`
# service mounts this file and alerts.yml). The daemon serves /metrics on
# its --metrics address (9100 in the image); tests/monitoring_test.sh runs
# `promtool check config` on this file and a real prometheus against a
# daemon on loopback with the same job.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: isostreamd
    metrics_path: /metrics
    static_configs:
      - targets: ["isostreamd:9100"]
