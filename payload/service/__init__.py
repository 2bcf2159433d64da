"""The live service behind `payload run`: capture, isolated inference, decision, MAVLink, health."""
