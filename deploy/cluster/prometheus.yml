# Prometheus for deploy/cluster/docker-compose.yml: every shard daemon and
# the standby (each names its shard in isostream_shard), with the cluster
# alerts of deploy/alerts.yml.
global:
  scrape_interval: 5s
  evaluation_interval: 5s
rule_files: ["/etc/prometheus/alerts.yml"]
scrape_configs:
  - job_name: isostreamd
    static_configs:
      - targets: ["shard-0:9100", "shard-1:9100", "shard-2:9100", "standby:9100"]
