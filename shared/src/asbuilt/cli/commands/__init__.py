"""One module per `asbuilt` command, each with add_arguments(parser) and run(args)."""
