"""What runs one robot's episode: the running services, the services in this process, a recording."""
