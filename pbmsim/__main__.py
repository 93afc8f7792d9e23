from pbmsim.cli import main  # installs the signal handling before anything heavy is imported

if __name__ == "__main__":
    main()
