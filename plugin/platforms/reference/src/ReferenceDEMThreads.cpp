#include "ReferenceDEMThreads.h"
#include <chrono>
#include <map>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define VIBRO_PAUSE() _mm_pause()
#else
#define VIBRO_PAUSE() std::this_thread::yield()
#endif

using namespace VibroOpenMM;
using namespace std;

namespace {

/** How long an idle worker polls for the next task before it blocks. */
const chrono::microseconds IdleSpin(500);
/** How long member 0 polls for the end of the tasks that other members claimed before it blocks. */
const chrono::microseconds SyncSpin(50);
/** Pause instructions between two polls of a wait (a few microseconds), each followed by a yield. */
const int PausesPerPoll = 64;

} // namespace

DEMThreadTeam::DEMThreadTeam(int numThreads)
    : numThreads(numThreads > 0 ? numThreads : max(1, (int) thread::hardware_concurrency())), task(nullptr),
      state((uint64_t) this->numThreads), done(0), sleepers(0), stop(false) {
    // state: run 0 with every task claimed, so the workers wait for the first run
    for (int t = 1; t < this->numThreads; t++)
        workers.emplace_back(&DEMThreadTeam::work, this);
}

DEMThreadTeam::~DEMThreadTeam() {
    stop.store(true);
    notify();
    for (thread& w : workers)
        w.join();
}

template <class Pred>
void DEMThreadTeam::waitFor(Pred pred, chrono::microseconds spin) {
    // Poll first (the awaited change usually comes within microseconds), yielding the core between
    // polls so that a runnable member waiting for this core gets it; then block.
    const auto start = chrono::steady_clock::now();
    for (int k = 1; !pred(); k++) {
        VIBRO_PAUSE();
        if (k % PausesPerPoll != 0)
            continue;
        if (chrono::steady_clock::now() - start > spin) {
            unique_lock<mutex> guard(lock);
            sleepers++;
            wake.wait(guard, pred);
            sleepers--;
            return;
        }
        this_thread::yield();
    }
}

void DEMThreadTeam::notify() {
    // A waiter counts itself in sleepers before it tests its condition under the lock, so either it
    // sees the change or it is counted here; taking the lock makes sure it is waiting.
    if (sleepers.load() > 0) {
        { lock_guard<mutex> guard(lock); }
        wake.notify_all();
    }
}

void DEMThreadTeam::runTasks(uint32_t generation) {
    // A claim succeeds only while the state still names this run, so a member that reads the task
    // of a later run never calls it with a claim of this one (and vice versa): run() publishes a new
    // task only after every task of the previous run is done.
    const function<void(int)>* f = task.load();
    uint64_t s = state.load();
    while ((uint32_t) (s >> 32) == generation && (int) (uint32_t) s < numThreads) {
        if (!state.compare_exchange_weak(s, s + 1))
            continue; // s now holds the current state
        try {
            (*f)((int) (uint32_t) s);
        }
        catch (...) {
            lock_guard<mutex> guard(errorLock);
            if (!error)
                error = current_exception();
        }
        if (done.fetch_add(1) + 1 == numThreads)
            notify();
        s = state.load();
    }
}

void DEMThreadTeam::work() {
    uint32_t seen = 0;
    while (true) {
        waitFor([&] { return (uint32_t) (state.load() >> 32) != seen || stop.load(); }, IdleSpin);
        if (stop.load())
            return;
        seen = (uint32_t) (state.load() >> 32);
        runTasks(seen);
    }
}

void DEMThreadTeam::run(const function<void(int)>& f) {
    if (numThreads == 1) {
        f(0);
        return;
    }
    error = nullptr;
    done.store(0);
    task.store(&f);
    const uint32_t generation = (uint32_t) (state.load() >> 32) + 1;
    state.store((uint64_t) generation << 32);
    notify();
    runTasks(generation);
    waitFor([&] { return done.load() == numThreads; }, SyncSpin);
    if (error)
        rethrow_exception(error);
}

shared_ptr<DEMThreadTeam> DEMThreadTeam::sharedTeam(OpenMM::ContextImpl& context, int numThreads) {
    static mutex registryLock;
    static map<OpenMM::ContextImpl*, weak_ptr<DEMThreadTeam> > registry;
    lock_guard<mutex> guard(registryLock);
    for (auto it = registry.begin(); it != registry.end();)
        it = (it->second.expired() ? registry.erase(it) : next(it));
    shared_ptr<DEMThreadTeam> team = registry[&context].lock();
    if (!team || (numThreads > 0 && team->size() != numThreads)) {
        team = make_shared<DEMThreadTeam>(numThreads);
        registry[&context] = team;
    }
    return team;
}
