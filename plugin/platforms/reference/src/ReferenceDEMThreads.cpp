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

/** How long an idle worker spins for the next task before it blocks. */
const chrono::microseconds IdleSpin(500);
/** How long a member spins at a barrier, or member 0 for the end of a task, before it blocks. */
const chrono::microseconds SyncSpin(50);

} // namespace

DEMThreadTeam::DEMThreadTeam(int numThreads)
    : numThreads(numThreads > 0 ? numThreads : max(1, (int) thread::hardware_concurrency())), task(nullptr),
      generation(0), barrierGeneration(0), remaining(0), barrierCount(0), sleepers(0), stop(false) {
    for (int t = 1; t < this->numThreads; t++)
        workers.emplace_back(&DEMThreadTeam::work, this, t);
}

DEMThreadTeam::~DEMThreadTeam() {
    stop.store(true);
    notify();
    for (thread& w : workers)
        w.join();
}

template <class Pred>
void DEMThreadTeam::waitFor(Pred pred, chrono::microseconds spin) {
    // Spin first (the other members are usually about to arrive), then block: on a loaded machine
    // a member that is not running gets the core instead of a spinning one.
    const auto start = chrono::steady_clock::now();
    for (int k = 1; !pred(); k++) {
        VIBRO_PAUSE();
        if ((k & 63) == 0 && chrono::steady_clock::now() - start > spin) {
            unique_lock<mutex> guard(lock);
            sleepers++;
            wake.wait(guard, pred);
            sleepers--;
            return;
        }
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

void DEMThreadTeam::work(int thread) {
    unsigned seen = 0;
    while (true) {
        waitFor([&] { return generation.load() != seen || stop.load(); }, IdleSpin);
        if (stop.load())
            return;
        seen = generation.load();
        (*task)(thread);
        if (remaining.fetch_sub(1) == 1)
            notify();
    }
}

void DEMThreadTeam::run(const function<void(int)>& f) {
    if (numThreads == 1) {
        f(0);
        return;
    }
    task = &f;
    remaining.store(numThreads - 1);
    generation.fetch_add(1);
    notify();
    // Member 0's exception waits for the workers (their task reads f) before it leaves run().
    exception_ptr error;
    try {
        f(0);
    }
    catch (...) {
        error = current_exception();
    }
    waitFor([&] { return remaining.load() == 0; }, SyncSpin);
    if (error)
        rethrow_exception(error);
}

void DEMThreadTeam::barrier() {
    if (numThreads == 1)
        return;
    const unsigned g = barrierGeneration.load();
    if (barrierCount.fetch_add(1) == numThreads - 1) {
        barrierCount.store(0);
        barrierGeneration.fetch_add(1);
        notify();
    }
    else
        waitFor([&] { return barrierGeneration.load() != g; }, SyncSpin);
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
