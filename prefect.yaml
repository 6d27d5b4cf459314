# The nightly deployment for teams that run Prefect work pools (`mana serve` does the same
# without a pool). Usage, against your Prefect server (PREFECT_API_URL or a profile names it):
#   prefect work-pool create mana-pool --type process
#   prefect deploy --name nightly          # from this folder
#   prefect worker start --pool mana-pool  # on a machine that can see the catalog
# Edit `catalog` (and `recipes`) to your paths, and `timezone` to the zone the cron is meant in
# (an IANA name), first. `mana serve` makes a deployment of its own (nightly/mana-serve): the
# two do not take each other over, and stopping serve pauses only its own.
name: mana
prefect-version: 3.4.0

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $MANA_HOME }}"

deployments:
  - name: nightly
    description: Every recipe in recipes/ over the catalog, then a summary.
    tags: [mana, nightly]
    entrypoint: flows/enrich.py:nightly
    parameters:
      catalog: /data/mana/catalog
      recipes: recipes
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
    work_pool:
      name: mana-pool
