# agrifleet on Docker: the mission service, PostgreSQL, and five PX4 SITL autopilots (SIH,
# headless) on one network. `docker compose up --build`, then open http://localhost:8000/
# with GCS_OPERATOR_KEY and GCS_FARM_KEY set in the environment (the API keys; no defaults).
#
# Wiring (checked by tests/unit/test_compose.py): PX4 instance i is system id i+1 and sends
# its offboard MAVLink link to the service at gcs:14540+i; the service listens on
# udpin://0.0.0.0:14540+i for it (GCS_VEHICLES). Docker could not run where this file was
# written: what is tested is that it parses and matches the service's settings.

name: agrifleet

x-px4: &px4
  image: px4io/px4-sitl:${PX4_TAG:-latest}
  entrypoint: ["/bin/sh", "/agrifleet/px4-sitl-entry.sh"]
  volumes:
    - ./docker/px4-sitl-entry.sh:/agrifleet/px4-sitl-entry.sh:ro
  depends_on:
    gcs:
      condition: service_started
  restart: unless-stopped

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: agrifleet
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-agrifleet}
      POSTGRES_DB: agrifleet
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U agrifleet -d agrifleet"]
      interval: 5s
      timeout: 3s
      retries: 20

  gcs:
    build: .
    hostname: gcs
    depends_on:
      postgres:
        condition: service_healthy
    environment:
      GCS_HOST: 0.0.0.0
      GCS_PORT: "8000"
      GCS_DATABASE_URL: postgresql+psycopg://agrifleet:${POSTGRES_PASSWORD:-agrifleet}@postgres:5432/agrifleet
      GCS_DATA_DIR: /data
      GCS_DEFAULT_BACKEND: pymavlink
      # what each control mode strayed on PX4 SITL (tests/px4): plans nearer an obstacle than
      # this plus the drone's half-span are refused
      GCS_TRACKING_ALLOWANCE_M: '{"trajectory": 1.5, "smc": 0.6}'
      GCS_VEHICLES: >-
        [{"url": "udpin://0.0.0.0:14540", "name": "drone1"},
         {"url": "udpin://0.0.0.0:14541", "name": "drone2"},
         {"url": "udpin://0.0.0.0:14542", "name": "drone3"},
         {"url": "udpin://0.0.0.0:14543", "name": "drone4"},
         {"url": "udpin://0.0.0.0:14544", "name": "drone5"}]
      GCS_API_KEYS: '{"${GCS_OPERATOR_KEY:?set GCS_OPERATOR_KEY}": "operator", "${GCS_FARM_KEY:?set GCS_FARM_KEY}": "farm-system"}'
    ports:
      - "8000:8000"
    volumes:
      - gcsdata:/data
    restart: unless-stopped

  px4-0:
    <<: *px4
    hostname: px4-0
    environment:
      PX4_INSTANCE: "0"
      PX4_SIM_MODEL: sihsim_quadx
      MAVLINK_PARTNER: gcs

  px4-1:
    <<: *px4
    hostname: px4-1
    environment:
      PX4_INSTANCE: "1"
      PX4_SIM_MODEL: sihsim_quadx
      MAVLINK_PARTNER: gcs

  px4-2:
    <<: *px4
    hostname: px4-2
    environment:
      PX4_INSTANCE: "2"
      PX4_SIM_MODEL: sihsim_quadx
      MAVLINK_PARTNER: gcs

  px4-3:
    <<: *px4
    hostname: px4-3
    environment:
      PX4_INSTANCE: "3"
      PX4_SIM_MODEL: sihsim_quadx
      MAVLINK_PARTNER: gcs

  px4-4:
    <<: *px4
    hostname: px4-4
    environment:
      PX4_INSTANCE: "4"
      PX4_SIM_MODEL: sihsim_quadx
      MAVLINK_PARTNER: gcs

volumes:
  pgdata:
  gcsdata:
