from pbmsim.cli import main

main()
