# Example Prometheus scrape configuration for a lab of aero2 benches (docs/metrics.md).
#
# Each bench's aero2d serves http://<bench>:9871/metrics. The default configuration listens on loopback
# only (metrics.listen: 127.0.0.1:9871), so either run a Prometheus agent on each bench PC and remote-write
# to the lab's server, or set on each bench, deliberately,
#     metrics: {listen: 0.0.0.0:9871, allow_remote: true}
# behind the lab network's firewall (the endpoint is read-only and unauthenticated: docs/metrics.md
# "Security").
global:
  scrape_interval: 5s      # the dashboard's panels assume ≤ 15 s
  scrape_timeout: 2s
  evaluation_interval: 15s

scrape_configs:
  - job_name: aero2
    metrics_path: /metrics
    static_configs:
      # One target per bench; `instance` (host:port) is the bench on the dashboard, `bench` a readable name.
      - targets: ["bench-01.lab.example:9871"]
        labels: {bench: "bench-01", room: "B214"}
      - targets: ["bench-02.lab.example:9871"]
        labels: {bench: "bench-02", room: "B214"}
      - targets: ["bench-03.lab.example:9871"]
        labels: {bench: "bench-03", room: "B214"}
      # ... up to the lab's 10-20 benches; or use file_sd_configs with one file the lab's inventory writes:
      #   file_sd_configs: [{files: ["/etc/prometheus/aero2-benches.yml"]}]

# A bench whose aero2d is down shows up as up{job="aero2"} == 0; one that is up but faulted as
# aero2_state{state="faulted"} == 1 or aero2_fault_latched == 1 (alert rules: docs/metrics.md).
