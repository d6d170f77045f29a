"""Distributed deployment: node profiles, zenoh access control, certificates, systemd units, network lab and bench."""
