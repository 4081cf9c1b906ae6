from hilo_cli.cli import main

main()
